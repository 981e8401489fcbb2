"""A scene's published COLMAP database, checked, and its pairs between the kept photos.

The database has no descriptors table (MegaScenes keeps them apart): raw matches come from
``matches``, inliers and configuration from ``two_view_geometries``, keypoint counts from
``keypoints``, all without reading a blob (:meth:`doppel_data.colmap.database.Database.pairs`).
"""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pandas as pd

from doppel_data.bucket.layout import name_key, photo
from doppel_data.colmap.database import Database
from doppel_data.errors import UsageError
from doppel_data.labels.pairs import label_pairs

HEADER = b"SQLite format 3\x00"
TABLES = ("images", "keypoints", "matches", "two_view_geometries")


def check_database(path: Path) -> None:
    """Refuse a file that is not SQLite, is shorter than its header says, or lacks COLMAP's
    tables (one line, exit 2)."""
    with open(path, "rb") as f:
        head = f.read(100)
    if not head.startswith(HEADER):
        raise UsageError(f"{path.name}: not an SQLite database (a COLMAP database is one)")
    page_size = int.from_bytes(head[16:18], "big")
    page_size = 65536 if page_size == 1 else page_size
    pages = int.from_bytes(head[28:32], "big")
    size = path.stat().st_size
    if pages and size < pages * page_size:
        raise UsageError(
            f"{path.name}: cut short ({size:,} of {pages * page_size:,} bytes); fetch it again"
        )
    try:
        con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
        try:
            found = {r[0] for r in con.execute("SELECT name FROM sqlite_master")}
        finally:
            con.close()
    except sqlite3.DatabaseError as e:
        raise UsageError(f"{path.name}: not a readable SQLite database ({e})") from None
    missing = [t for t in TABLES if t not in found]
    if missing:
        raise UsageError(f"{path.name}: not a COLMAP database (no {', '.join(missing)} table)")


def database_names(db: Path, images: pd.DataFrame) -> tuple[pd.Series, pd.Series]:
    """Database image name -> image id and -> direction, for the kept photos: matched by
    subcategory and file name whatever prefix either path carries (a name without a
    subcategory matches by file name)."""
    by_file: dict[str, list[int]] = {}
    for k, files in enumerate(images["files"]):
        for _, file in files:
            by_file.setdefault(name_key(file), []).append(k)
    subcats = [{name_key(s) for s, _ in files} for files in images["files"]]
    ids, dirs = {}, {}
    for name in Database(db).image_ids():
        sub, file = photo(name)
        for k in by_file.get(file, []):
            if sub is None or sub in subcats[k]:
                ids[name] = images["image_id"].iloc[k]
                dirs[name] = images["direction"].iloc[k]
                break
    return pd.Series(ids, dtype=object), pd.Series(dirs, dtype=object)


def scene_pairs(
    scene: str, db: Path, images: pd.DataFrame, min_inliers: int
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """pairs.parquet rows: every pair of kept photos with raw matches in the database; and
    each kept photo's local path beside its database name (what ``matches`` reads)."""
    ids, dirs = database_names(db, images)
    local = dict(zip(images["image_id"], images["local_path"], strict=True))
    names = pd.DataFrame({"local_path": ids.map(local), "name": ids.index})
    names = names.drop_duplicates("local_path").sort_values("local_path")
    pairs = label_pairs(scene, Database(db).pairs(), ids, dirs, min_inliers)
    return pairs, names.reset_index(drop=True)
