"""One MegaScenes scene as the bucket publishes it, read once and kept in the scene folder:
its id, category and index rows, its subcategory graph, what ``raw_metadata.json`` says of
each file, and its pictures. The ``megascenes`` import and ``megadepth --megascenes`` both
read a scene through this, so a photo is named, labelled, credited and fetched one way.

What was read is kept in the scene's ``.state/megascenes/`` (a bucket file's absence too), so
a second run asks the bucket for nothing under ``images/``.
"""

from __future__ import annotations

import hashlib
import json
import logging
from collections.abc import Iterable
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow.parquet as pq

from doppel_data.bucket import layout, metadata
from doppel_data.bucket.photos import category_nodes
from doppel_data.bucket.roots import Missing, Root
from doppel_data.errors import UsageError
from doppel_data.images.decode import decode
from doppel_data.images.hashes import dhash_hex
from doppel_data.progress import progress_bar
from doppel_data.scene.files import write_bytes_atomic, write_table
from doppel_data.web.walk import CategoryNode

log = logging.getLogger(__name__)


@dataclass
class BucketScene:
    """A scene of the bucket: ``root`` read through, ``state`` the scene's own copy."""

    root: Root
    state: Path
    scene_id: int
    category: str
    index: pd.DataFrame  # the index's rows of the scene
    _raw: dict[str, dict[str, metadata.PhotoMetadata]] = field(default_factory=dict)

    @classmethod
    def open(cls, root: Root, ref: str, state: Path) -> BucketScene:
        """The scene ``ref`` names (an id or a category): read from the bucket once, then
        from ``state``."""
        info, rows = state / "scene.json", state / "index.parquet"
        if info.is_file() and rows.is_file():
            known = json.loads(info.read_text())
            if known.get("ref") == ref.strip():
                index = pq.read_table(rows).to_pandas()
                return cls(root, state, known["scene_id"], known["category"], index)
        categories = metadata.read_categories(root.cached(layout.CATEGORIES))
        scene_id, category = metadata.resolve(ref, categories)
        table = metadata.index_rows(root.cached(layout.INDEX), category)
        if table.num_rows == 0:
            raise UsageError(f"MegaScenes scene {scene_id} ({category}) has no photos in the index")
        write_table(table, rows)
        known = {"ref": ref.strip(), "scene_id": scene_id, "category": category}
        write_bytes_atomic(info, json.dumps(known).encode())
        log.info("%s: scene %d, %s index rows", category, scene_id, f"{table.num_rows:,}")
        return cls(root, state, scene_id, category, table.to_pandas())

    def optional(self, key: str) -> Path | None:
        """A bucket file kept in the state folder; None when the bucket has none (which is
        remembered too: a rerun asks nothing)."""
        dest = self.state / f"{hashlib.sha1(key.encode()).hexdigest()[:16]}-{Path(key).name}"
        absent = dest.with_name(dest.name + ".absent")
        if absent.exists():
            return None
        try:
            self.root.fetch(key, dest)
        except Missing:
            write_bytes_atomic(absent, key.encode())
            return None
        return dest

    def categories(self) -> list[CategoryNode]:
        """The scene's categories from ``subcats.json``, labelled by the crawl's rules."""
        path = self.optional(layout.subcats_key(self.scene_id))
        subcats = metadata.read_subcats(path, self.category)
        return category_nodes(subcats, set(self.index["subcat"]))

    def files(self) -> dict[str, list[dict[str, Any]]]:
        """One entry per file (by :func:`~doppel_data.bucket.layout.name_key`): its index
        rows, one per subcategory it is stored under, by subcategory."""
        keys = [
            layout.name_key(f) if f else layout.photo(i)[1]
            for f, i in zip(self.index["image_name"], self.index["image"], strict=True)
        ]
        records = self.index.to_dict("records")  # once: per group it is 1,000 times slower
        order = sorted(range(len(keys)), key=lambda k: (keys[k], str(records[k]["subcat"])))
        out: dict[str, list[dict[str, Any]]] = {}
        for k in order:
            out.setdefault(keys[k], []).append(records[k])
        return out

    def metadata(self, file: str, entries: list[dict[str, Any]]) -> metadata.PhotoMetadata:
        """What the first subcategory whose ``raw_metadata.json`` knows the file says of it
        (each of those files fetched once); nothing known is an empty record."""
        for e in entries:
            if e["subcat"] not in self._raw:
                key = layout.raw_metadata_key(self.scene_id, e["subcat"])
                self._raw[e["subcat"]] = metadata.read_raw_metadata(self.optional(key))
            found = self._raw[e["subcat"]].get(file)  # both keyed by layout.name_key
            if found is not None:
                return found
        return metadata.PhotoMetadata()

    def picture_key(self, file: str, entries: list[dict[str, Any]]) -> str:
        """The bucket key of a file: its copy under its first subcategory."""
        return layout.picture_key(self.scene_id, entries[0]["subcat"], file)


def local_path(key: str) -> str:
    """Where a picture goes in a scene: named by its bucket key, so a rerun finds it."""
    suffix = Path(key).suffix.lower() or ".jpg"
    return f"images/{hashlib.sha1(key.encode()).hexdigest()[:20]}{suffix}"


def fetch_picture(root: Root, key: str, scene_root: Path, max_pixels: int) -> dict[str, Any]:
    """Fetch one picture into the scene (nothing when it is there), check that it decodes;
    the images.parquet columns it fills (``status`` failed with a reason when it is missing
    or corrupt, a corrupt copy removed so the next run fetches it again)."""
    rel = local_path(key)
    dest = scene_root / rel
    try:
        root.fetch(key, dest)
        data = dest.read_bytes()
        width, height, _ = decode(data, max_pixels)
    except Missing as e:
        return {"status": "failed", "reason": str(e)}
    except ValueError as e:
        dest.unlink(missing_ok=True)
        return {"status": "failed", "reason": str(e)}
    return {
        "status": "ok",
        "reason": None,
        "url": root.address(key),
        "local_path": rel,
        "local_width": width,
        "local_height": height,
        "sha1": hashlib.sha1(data).hexdigest(),
        "size_bytes": len(data),
        "local_bytes": len(data),
        "dhash": dhash_hex(data),
    }


def fetch_pictures(
    root: Root, keys: Iterable[str], scene_root: Path, max_pixels: int, downloads: int
) -> list[dict[str, Any]]:
    """:func:`fetch_picture` of every key, ``downloads`` at once, in the keys' order."""
    keys = list(keys)
    out: list[dict[str, Any]] = [{} for _ in keys]
    with (
        progress_bar("downloading", total=len(keys)) as advance,
        ThreadPoolExecutor(max_workers=downloads) as pool,
    ):
        jobs = {
            pool.submit(fetch_picture, root, key, scene_root, max_pixels): n
            for n, key in enumerate(keys)
        }
        for job in as_completed(jobs):
            out[jobs[job]] = job.result()
            advance(1)
    return out
