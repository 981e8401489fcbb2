"""``export --format ids``: a release that names every photo exactly and ships none.

``images.parquet`` has a row per photo the sets use, keyed by its manifest path (where
``hydrate`` puts it again): its source, and what fetches and checks it. A Commons photo: its
title, page id, the version's upload time, the original's sha1 as the API reports it, the
thumbnail width used and the dHash of the photo as it was built. A MegaScenes photo: its
bucket address. A local or MegaDepth photo: the sha1 the user's own copy must have. A mirror:
the path of its original (hydrate mirrors it again). The sets, credits, the card, Croissant and
SHA256SUMS come as with every format; a Commons-only release of the paper's size is a few MB.
"""

from __future__ import annotations

import hashlib
import logging
import shutil
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow as pa

from doppel_data.errors import UsageError
from doppel_data.images.hashes import as_hex, dhash
from doppel_data.progress import progress_bar
from doppel_data.publish.licenses import source_of
from doppel_data.scene import markers
from doppel_data.scene.files import write_bytes_atomic, write_table
from doppel_data.scene.folder import is_flip, manifest_path, parse_manifest_path, source_id
from doppel_data.stages.export import credits
from doppel_data.stages.export.common import Exported
from doppel_data.stages.export.config import ExportConfig

log = logging.getLogger(__name__)

FILE = "images.parquet"
SCHEMA = pa.schema(
    [
        ("path", pa.string()),  # the manifest path (relative to data/), where hydrate puts it
        ("image_id", pa.string()),
        ("source", pa.string()),  # commons | megascenes | folder | synth | megadepth | mirror
        ("mirror_of", pa.string()),  # a mirror: its original's path
        ("title", pa.string()),
        ("page_id", pa.int64()),
        ("timestamp", pa.string()),  # the version's upload time (Commons)
        ("sha1", pa.string()),  # Commons: the original's, as the API says; else the file's
        ("file_sha1", pa.string()),  # the photo as it was built
        ("width", pa.int64()),  # the thumbnail width used (Commons)
        ("height", pa.int64()),
        ("dhash", pa.string()),  # 16 hex digits of the photo as it was built
        ("url", pa.string()),  # a MegaScenes photo's address: a URL, or its key in the bucket
        ("description_url", pa.string()),
    ]
)
COLUMNS = (
    "image_id",
    "local_path",
    "title",
    "page_id",
    "timestamp",
    "sha1",
    "url",
    "description_url",
)
ASSETS = Path(__file__).parent / "assets"


def _row(
    path: str, image_id: str, file: Path, known: pd.DataFrame, imported: bool = False
) -> dict[str, Any]:
    """What the release says of one photo (``imported``: of a MegaScenes scene, whose copy
    comes from the bucket, not from Commons)."""
    from PIL import Image

    data = file.read_bytes()
    with Image.open(file) as im:
        width, height = im.size
    own = known.loc[image_id] if image_id in known.index else pd.Series(dtype=object)
    flipped = is_flip(image_id)
    source = "mirror" if flipped else "megascenes" if imported else source_of(image_id)

    def value(name: str) -> Any:
        v = own.get(name)
        return None if v is None or (not isinstance(v, str) and pd.isna(v)) else v

    commons = source == "commons"
    return {
        "path": path,
        "image_id": image_id,
        "source": source,
        "mirror_of": None,
        "title": value("title"),
        "page_id": int(value("page_id")) if commons and value("page_id") is not None else None,
        "timestamp": value("timestamp"),
        "sha1": value("sha1") if commons else hashlib.sha1(data).hexdigest(),
        "file_sha1": hashlib.sha1(data).hexdigest(),
        "width": width,
        "height": height,
        "dhash": as_hex(dhash(file)),
        "url": value("url") if source == "megascenes" else None,
        "description_url": value("description_url"),
    }


def from_bucket(folder: Path) -> bool:
    """Whether a scene's photos are MegaScenes' copies: an imported scene, or one made from a
    scene's published reconstructions (``megadepth --megascenes``, whose marker names it)."""
    if markers.read(folder, "megascenes") is not None:
        return True
    summary = (markers.read(folder, "megadepth") or {}).get("summary") or {}
    return summary.get("scene_id") is not None


class Photos:
    """The release's rows, one per photo path; a mirror brings its original's row too."""

    def __init__(self, data: Path) -> None:
        self.data = data
        self.rows: dict[str, dict[str, Any]] = {}
        self._scenes: dict[tuple[str, str], tuple[pd.DataFrame, bool]] = {}

    def _known(self, root: str, scene: str) -> tuple[pd.DataFrame, bool]:
        """The scene's images, and whether it was imported from MegaScenes."""
        if (root, scene) not in self._scenes:
            folder = self.data / root / scene
            images = credits.scene_images(folder, COLUMNS)
            self._scenes[(root, scene)] = (images, from_bucket(folder))
        return self._scenes[(root, scene)]

    def add(self, path: str, image_id: str) -> None:
        if path in self.rows:
            return
        root, scene, _ = parse_manifest_path(path)
        known, imported = self._known(root, scene)
        self.rows[path] = _row(path, image_id, self.data / path, known, imported)
        if is_flip(image_id):
            original = source_id(image_id)
            local = known.loc[original, "local_path"] if original in known.index else None
            if local is None:
                raise UsageError(f"{path}: a mirror whose original {original} is not listed")
            self.rows[path]["mirror_of"] = manifest_path(root, scene, local)
            self.add(self.rows[path]["mirror_of"], original)

    def table(self) -> pa.Table:
        rows = sorted(self.rows.values(), key=lambda r: r["path"])
        return pa.Table.from_pylist(rows, schema=SCHEMA)


def write(config: ExportConfig, manifests: dict[str, pd.DataFrame], out: Path) -> Exported:
    """``images.parquet`` and the README of an ids release; no image file."""
    catalog, done = credits.Catalog(config.manifest_dir / "data"), Exported()
    photos = Photos(config.manifest_dir / "data")
    total = sum(len(df) for df in manifests.values())
    with progress_bar("describing photos", total=total) as advance:
        for name, df in manifests.items():
            done.files[name] = (df["path_a"].tolist(), df["path_b"].tolist())
            for r in df.itertuples(index=False):
                for path, image_id in ((r.path_a, r.image_a), (r.path_b, r.image_b)):
                    photos.add(path, image_id)
                    done.credit(catalog, path, path, image_id)
                advance(1)
    table = photos.table()
    write_table(table, out / FILE)
    shutil.copyfile(config.manifest_dir / "card.json", out / "card.json")
    write_bytes_atomic(out / "README.md", (ASSETS / "ids_readme.md").read_bytes())
    by_source = table.group_by("source").aggregate([([], "count_all")]).to_pylist()
    log.info(
        "ids release: %s photos (%s), no image file",
        f"{table.num_rows:,}",
        ", ".join(f"{r['source']} {r['count_all']:,}" for r in by_source),
    )
    return done
