"""One scene's extraction and matching in shards: what a worker does with one, and how the
driver merges it into the scene's one database (``mine-pairs --executor ray``).

A shard is a file: ``colmap/shards/<phase>-<key>.db`` beside a done marker
``<phase>-<key>.json`` written last, the key a digest of the database settings and the
shard's images or pairs. A worker writes its shard under a temporary name and renames it
into place, so a worker killed mid-shard leaves nothing that looks finished; Ray runs the
shard again. The driver alone writes the scene's database: it merges each finished shard,
then deletes it.

- **Extraction:** a worker runs pycolmap's extraction on its images into a database of its
  own; the driver merges the shards with pycolmap's ``Database.merge`` (which numbers the
  images anew), pairwise, then into the scene's database, and stamps the settings again.
- **Matching:** a worker copies the scene's database into its shard with the keypoints and
  descriptors of its pairs' images only (every other table whole, so image ids are the
  scene's), matches and verifies its pairs there; the driver copies the shard's
  ``matches`` and ``two_view_geometries`` rows into the scene's database.
"""

from __future__ import annotations

import json
import os
import sqlite3
import uuid
from pathlib import Path
from typing import Any

from doppel_data.colmap import options
from doppel_data.colmap.options import ColmapConfig
from doppel_data.errors import UsageError

PER_IMAGE = ("keypoints", "descriptors")  # copied for a matching shard's images only
PER_PAIR = ("matches", "two_view_geometries")  # what a matching shard adds
STAMP = "doppel_settings"  # the settings stamp (doppel_data.colmap.features.use_database)


def shard_paths(folder: Path, phase: str, key: str) -> tuple[Path, Path]:
    """The shard's database and its done marker."""
    return folder / f"{phase}-{key}.db", folder / f"{phase}-{key}.json"


def finished(folder: Path, phase: str, key: str) -> Path | None:
    """The shard's database when its marker says it is whole (None: to do)."""
    db, marker = shard_paths(folder, phase, key)
    if not (db.is_file() and marker.is_file()):
        return None
    try:
        ok = json.loads(marker.read_text()).get("key") == key
    except (OSError, ValueError):
        ok = False
    return db if ok else None


def _finish(tmp: Path, folder: Path, phase: str, key: str, count: int) -> str:
    db, marker = shard_paths(folder, phase, key)
    con = sqlite3.connect(tmp)  # one self-contained file: no write-ahead log beside it
    try:
        con.execute("PRAGMA journal_mode = DELETE")
    finally:
        con.close()
    os.replace(tmp, db)
    started = folder / f"{phase}-{key}.started"
    started.unlink(missing_ok=True)
    body = json.dumps({"key": key, "phase": phase, "items": count, "pid": os.getpid()})
    marker_tmp = marker.with_name(f".{marker.name}.{uuid.uuid4().hex}")
    marker_tmp.write_text(body)
    os.replace(marker_tmp, marker)  # last: the shard is whole
    return str(db)


def _begin(folder: Path, phase: str, key: str) -> Path:
    """A temporary database for the shard, and a note of which process works on it (what a
    test kills, and what a person looking at a stuck run reads)."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"{phase}-{key}.started").write_text(json.dumps({"pid": os.getpid()}))
    return folder / f".{phase}-{key}.{uuid.uuid4().hex}.db"


def extract_shard(
    config: ColmapConfig, image_dir: str, names: list[str], folder: str, key: str, threads: int
) -> str:
    """A worker's extraction shard: SIFT of ``names`` into a database of its own."""
    from doppel_data.colmap.features import extract

    options.quiet()
    tmp = _begin(Path(folder), "extract", key)
    opts = options.extraction_options(config)
    opts.num_threads = threads
    extract(tmp, Path(image_dir), names, opts, options.device(config.device))
    return _finish(tmp, Path(folder), "extract", key, len(names))


def match_shard(
    config: ColmapConfig,
    database: str,
    pairs: list[tuple[str, str]],
    folder: str,
    key: str,
    threads: int,
) -> str:
    """A worker's matching shard: the scene's database cut to its pairs' images, its pairs
    matched and verified there."""
    from doppel_data.colmap.features import match

    options.quiet()
    tmp = _begin(Path(folder), "match", key)
    names = sorted({n for pair in pairs for n in pair})
    subset(Path(database), tmp, names)
    match(tmp, pairs, config, options.device(config.device), threads=threads)
    return _finish(tmp, Path(folder), "match", key, len(pairs))


def subset(source: Path, dest: Path, names: list[str]) -> None:
    """``dest``: ``source``'s tables, with the keypoints and descriptors of the images
    ``names`` only and no matches (the same image ids)."""
    dest.unlink(missing_ok=True)
    con = sqlite3.connect(dest)
    try:
        con.execute("ATTACH DATABASE ? AS src", (f"file:{source}?mode=ro",))
        tables = con.execute(
            "SELECT name, sql FROM src.sqlite_master WHERE type = 'table' "
            "AND name NOT LIKE 'sqlite_%'"
        ).fetchall()
        con.execute("CREATE TEMP TABLE wanted (name TEXT PRIMARY KEY)")
        con.executemany("INSERT INTO wanted VALUES (?)", [(n,) for n in names])
        for name, sql in tables:
            con.execute(sql)
            if name in PER_IMAGE:
                con.execute(
                    f"INSERT INTO main.{name} SELECT * FROM src.{name} WHERE image_id IN "
                    "(SELECT image_id FROM src.images WHERE name IN (SELECT name FROM wanted))"
                )
            elif name not in PER_PAIR:
                con.execute(f"INSERT INTO main.{name} SELECT * FROM src.{name}")
        for (sql,) in con.execute(
            "SELECT sql FROM src.sqlite_master WHERE type = 'index' AND sql IS NOT NULL"
        ).fetchall():
            con.execute(sql)
        con.commit()
        con.execute("DETACH DATABASE src")
    finally:
        con.close()


def merge_matches(database: Path, shard: Path) -> int:
    """A matching shard's pairs into the scene's database (rows replaced where a pair was
    there: merging a shard twice is merging it once); returns how many pairs."""
    check_database(shard)
    con = sqlite3.connect(database, timeout=60)
    try:
        con.execute("ATTACH DATABASE ? AS shard", (f"file:{shard}?mode=ro",))
        (count,) = con.execute("SELECT COUNT(*) FROM shard.matches").fetchone()
        with con:
            for table in PER_PAIR:
                con.execute(f"INSERT OR REPLACE INTO main.{table} SELECT * FROM shard.{table}")
        con.execute("DETACH DATABASE shard")
    finally:
        con.close()
    return int(count)


def merge_extracted(database: Path, shards: list[Path], work: Path) -> None:
    """Extraction shards into the scene's database: merged pairwise (pycolmap numbers the
    images of a merge anew), then with the scene's database, whose settings stamp is kept."""
    import pycolmap

    for shard in shards:
        check_database(shard)
    level = list(shards)
    n = 0
    while len(level) > 1:
        nxt = []
        for i in range(0, len(level) - 1, 2):
            out = work / f".merge-{uuid.uuid4().hex}-{n}.db"
            n += 1
            _merge(pycolmap, level[i], level[i + 1], out)
            nxt.append(out)
        if len(level) % 2:
            nxt.append(level[-1])
        for path in level:
            if path.name.startswith(".merge-"):
                path.unlink()
        level = nxt
    if not level:
        return
    stamp = _read_stamp(database)
    out = work / f".merge-{uuid.uuid4().hex}-main.db"
    _merge(pycolmap, database, level[0], out)
    if level[0].name.startswith(".merge-"):
        level[0].unlink()
    _write_stamp(out, stamp)
    for suffix in ("-wal", "-shm"):
        Path(f"{database}{suffix}").unlink(missing_ok=True)
    os.replace(out, database)


def _merge(pycolmap: Any, a: Path, b: Path, out: Path) -> None:
    first, second, merged = (pycolmap.Database.open(p) for p in (a, b, out))
    try:
        pycolmap.Database.merge(first, second, merged)
    finally:
        for db in (first, second, merged):
            db.close()


def _read_stamp(database: Path) -> list[tuple[str, str]]:
    con = sqlite3.connect(database)
    try:
        has = con.execute(
            "SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = ?", (STAMP,)
        ).fetchone()
        return con.execute(f"SELECT key, value FROM {STAMP}").fetchall() if has else []
    finally:
        con.close()


def _write_stamp(database: Path, rows: list[tuple[str, str]]) -> None:
    con = sqlite3.connect(database)
    try:
        with con:
            con.execute(
                f"CREATE TABLE IF NOT EXISTS {STAMP} (key TEXT PRIMARY KEY NOT NULL, "
                "value TEXT NOT NULL)"
            )
            con.executemany(f"INSERT OR REPLACE INTO {STAMP} VALUES (?, ?)", rows)
    finally:
        con.close()


def check_database(path: Path) -> None:
    """Refuse a shard that is not a COLMAP database (one line, exit 2; nothing merged)."""
    try:
        con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
        try:
            names = {n for (n,) in con.execute("SELECT name FROM sqlite_master")}
        finally:
            con.close()
    except sqlite3.DatabaseError:
        names = set()
    if not {"images", "keypoints", *PER_PAIR} <= names:
        raise UsageError(f"{path}: not a COLMAP database (a shard's); nothing was merged")
