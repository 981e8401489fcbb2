"""Credits for every exported photo: who made it, under which license, where it came from.

Almost every Commons file is CC BY or CC BY-SA: they may be shared only with the author, the
license and a link, and a mirrored copy must say it was modified. Every export writes
``credits.csv`` (one row per image file it holds) and ``CREDITS.md`` (grouped by license).
"""

from __future__ import annotations

import csv
import io
from collections import defaultdict
from pathlib import Path

import pandas as pd

from doppel_data.publish.licenses import source_of
from doppel_data.scene.files import read_columns, write_bytes_atomic
from doppel_data.scene.folder import is_flip, parse_manifest_path, source_id

COLUMNS = (
    "path",
    "source",
    "source_url",
    "title",
    "author",
    "license",
    "license_url",
    "sha1",
    "derived",
)
_WANTED = ("image_id", "title", "description_url", "license", "license_url", "artist", "sha1")


def scene_images(folder: Path, columns: tuple[str, ...]) -> pd.DataFrame:
    """Those columns of a scene's images and mirrors (the ones a file has: older files lack
    the newer columns), by image id; the credits and the ids release read them."""
    import pyarrow.parquet as pq

    tables = []
    for path in (folder / "images.parquet", folder / "flip" / "images.parquet"):
        if path.is_file():
            have = set(pq.read_schema(path).names)
            tables.append(read_columns(path, [c for c in columns if c in have]))
    frame = pd.concat(tables) if tables else pd.DataFrame(columns=list(columns))
    return frame.drop_duplicates("image_id").set_index("image_id")


class Catalog:
    """The credit fields of images, read once per scene folder of a manifest's data root."""

    def __init__(self, data_root: Path) -> None:
        self.data_root = data_root
        self._scenes: dict[tuple[str, str], pd.DataFrame] = {}

    def _scene(self, root: str, scene: str) -> pd.DataFrame:
        key = (root, scene)
        if key not in self._scenes:
            self._scenes[key] = scene_images(self.data_root / root / scene, _WANTED)
        return self._scenes[key]

    def row(self, export_path: str, manifest_path: str, image_id: str) -> dict[str, object]:
        """The credits row of one exported file (a mirror credits its original's author)."""
        root, scene, _ = parse_manifest_path(manifest_path)
        table = self._scene(root, scene)
        own = table.loc[image_id] if image_id in table.index else None
        original = source_id(image_id)
        base = table.loc[original] if original in table.index else own

        def field(name: str) -> object:
            for r in (base, own):
                if r is not None and pd.notna(r.get(name)):
                    return r.get(name)
            return None

        return {
            "path": export_path,
            "source": source_of(image_id),
            "source_url": field("description_url"),
            "title": field("title"),
            "author": field("artist"),
            "license": field("license"),
            "license_url": field("license_url"),
            "sha1": field("sha1"),
            "derived": is_flip(image_id),
        }


def write(out_dir: Path, rows: list[dict[str, object]]) -> None:
    """``credits.csv`` (sorted by path) and ``CREDITS.md`` (by license, with counts)."""
    rows = sorted({r["path"]: r for r in rows}.values(), key=lambda r: str(r["path"]))
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows({k: ("" if v is None else v) for k, v in r.items()} for r in rows)
    write_bytes_atomic(out_dir / "credits.csv", buf.getvalue().encode())
    by_license: dict[str, list[dict[str, object]]] = defaultdict(list)
    for r in rows:
        by_license[str(r["license"] or "license unknown")].append(r)
    lines = ["# Credits", "", f"{len(rows):,} image files; `credits.csv` has every field.", ""]
    lines += ["| license | files |", "|---|---|"]
    lines += [f"| {k} | {len(v):,} |" for k, v in sorted(by_license.items())]
    for name, group in sorted(by_license.items()):
        lines += ["", f"## {name} ({len(group):,} files)", ""]
        for r in group:
            author = r["author"] or "author unknown"
            url = f" <{r['source_url']}>" if r["source_url"] else ""
            derived = " (mirrored: modified from the original)" if r["derived"] else ""
            lines.append(f"- `{r['path']}`: {r['title'] or '-'} by {author}{url}{derived}")
    write_bytes_atomic(out_dir / "CREDITS.md", ("\n".join(lines) + "\n").encode())
