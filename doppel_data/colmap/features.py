"""Extract and match only what a database lacks, under the settings it was filled with.

A database is keyed by its settings (:func:`use_database`): the stage that owns it (mine-pairs
for a scene, megadepth for its scenes) moves a database filled under other settings aside to
``colmap/database-<fingerprint>.db`` and starts (or takes back) the one of its own settings;
a stage that adds to another's database (flip) takes the settings it was filled with
(:func:`stamped`) and refuses an explicit flag that differs, naming it. So a
flip pair and a natural pair of one scene are always verified under the same rules.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import os
import tempfile
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import pandas as pd

from doppel_data.colmap import options
from doppel_data.colmap.database import MAX_IMAGES, Database, write_stamp
from doppel_data.colmap.options import ColmapConfig
from doppel_data.config import flag_name
from doppel_data.errors import UsageError
from doppel_data.progress import progress_bar
from doppel_data.scene.files import atomic_path
from doppel_data.scene.folder import Scene

log = logging.getLogger(__name__)

EXTRACT_CHUNK = 64  # images a pycolmap call
MATCH_CHUNK = 2000  # pairs a pycolmap call, at least


def _differences(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    out = []
    for key in sorted(set(old) | set(new)):
        if old.get(key) != new.get(key):
            name = flag_name(key) if key in (*options.DATABASE_FIELDS, "min_inliers") else key
            out.append(f"{name} {old.get(key)} (database) vs {new.get(key)} (this run)")
    return out


C = TypeVar("C", bound=ColmapConfig)


def stamped(config: C, db: Path) -> C:
    """``config`` with each COLMAP setting left unset (None) taken from the database's stamp
    (or the defaults, for a database not filled yet): a stage that adds to a database follows
    the settings that filled it unless a flag says otherwise."""
    stamp = Database(db).stamp() or {}
    defaults: dict[str, Any] = {f.name: f.default for f in dataclasses.fields(ColmapConfig)}
    recorded = {**stamp.get("settings", {}), "min_inliers": stamp.get("min_inliers")}
    filled: dict[str, Any] = {}
    for name in (*options.DATABASE_FIELDS, "min_inliers"):
        if getattr(config, name) is None:
            value = recorded.get(name)
            filled[name] = defaults[name] if value is None else value
    return dataclasses.replace(config, **filled) if filled else config


def archived(db: Path, fingerprint: str) -> Path:
    return db.with_name(f"{db.stem}-{fingerprint}{db.suffix}")


def use_database(config: ColmapConfig, db: Path, *, owner: bool) -> None:
    """Make ``db`` the database of these settings, or refuse (see the module doc)."""
    settings = options.database_settings(config)
    fp = options.settings_fingerprint(settings)
    want = {"fingerprint": fp, "settings": settings, "min_inliers": config.min_inliers}
    reader = Database(db)
    stamp = reader.stamp()
    if stamp is None and not reader.extracted():
        write_stamp(db, want)
        return
    if stamp is not None and stamp.get("fingerprint") == fp:
        if stamp.get("min_inliers") != config.min_inliers:
            if not owner:
                diff = _differences(
                    {"min_inliers": stamp.get("min_inliers")}, {"min_inliers": config.min_inliers}
                )
                _refuse(db, diff)
            write_stamp(db, want)
        return
    old = stamp or {"fingerprint": "unstamped", "settings": {}}
    diff = _differences(old["settings"], settings) if stamp else ["made by an older version"]
    if not owner:
        _refuse(db, diff)
    aside = archived(db, old["fingerprint"])
    db.replace(aside)
    log.warning(
        "%s was filled under other COLMAP settings (%s): kept as %s",
        db,
        "; ".join(diff),
        aside.name,
    )
    mine = archived(db, fp)
    if mine.exists():
        mine.replace(db)
        log.info("took back %s, filled under these settings", mine.name)
    write_stamp(db, want)


def _refuse(db: Path, diff: list[str]) -> None:
    raise UsageError(
        f"{db} was filled under other COLMAP settings: {'; '.join(diff)}. Use the settings the "
        "scene was mined with (one [colmap] section in a build), or mine the scene again"
    )


def extract(db: Path, image_dir: Path, names: list[str], opts: Any, dev: Any) -> None:
    """SIFT for these images (one pycolmap call)."""
    import pycolmap

    if not names:
        return
    pycolmap.extract_features(
        db,
        image_dir,
        image_names=names,
        camera_mode=pycolmap.CameraMode.PER_IMAGE,
        reader_options=pycolmap.ImageReaderOptions(),
        extraction_options=opts,
        device=dev,
    )


def match(
    db: Path,
    pairs: list[tuple[str, str]],
    config: ColmapConfig,
    dev: Any,
    threads: int | None = None,
) -> None:
    """Match and verify a list of name pairs (one pycolmap call; ``threads``: at most that
    many, for a worker given that many CPUs)."""
    import pycolmap

    if not pairs:
        return
    with tempfile.NamedTemporaryFile("w", suffix=".txt", delete=False) as f:
        f.write("".join(f"{a} {b}\n" for a, b in pairs))
        pair_file = f.name
    try:
        pairing = pycolmap.ImportedPairingOptions()
        pairing.match_list_path = pair_file
        matching = options.matching_options(config)
        if threads is not None:
            matching.num_threads = threads
        pycolmap.match_image_pairs(
            db,
            matching_options=matching,
            pairing_options=pairing,
            verification_options=options.verification_options(),
            device=dev,
        )
    finally:
        Path(pair_file).unlink(missing_ok=True)


def extract_missing(config: ColmapConfig, db: Path, image_dir: Path, names: list[str]) -> set[str]:
    """SIFT for the names not in the database yet; returns every name that has features."""
    dev = options.device(config.device)
    options.quiet()
    have = Database(db).extracted()
    todo = [n for n in names if n not in have]
    log.info(
        "extracting %d/%d images (%d already in the database)",
        len(todo),
        len(names),
        len(names) - len(todo),
    )
    opts = options.extraction_options(config)
    with progress_bar("extracting SIFT", total=len(todo)) as advance:
        for chunk in _chunks(todo, EXTRACT_CHUNK):
            extract(db, image_dir, chunk, opts, dev)
            advance(len(chunk))
    return Database(db).extracted()


def write_pair_file(path: Path, pairs: Iterable[tuple[str, str]]) -> int:
    """The hand-off to matching (hloc's format: ``name_a name_b`` a line), written atomically
    line by line; returns the number of pairs."""
    tmp = atomic_path(path)
    count = 0
    try:
        with open(tmp, "w", encoding="utf-8") as f:
            for a, b in pairs:
                if len(a.split()) != 1 or len(b.split()) != 1:
                    raise UsageError(
                        f"image name {a!r} or {b!r} holds whitespace: COLMAP's "
                        "pair lists can't name it; rename the file"
                    )
                f.write(f"{a} {b}\n")
                count += 1
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return count


def read_pair_file(path: Path, size: int) -> Iterator[list[tuple[str, str]]]:
    """The pairs of a pair file, ``size`` at a time."""
    with open(path, encoding="utf-8") as f:
        while chunk := [tuple(line.split()) for line in itertools.islice(f, size)]:
            yield chunk  # type: ignore[misc]


def match_missing(config: ColmapConfig, db: Path, pairs: Path | list[tuple[str, str]]) -> int:
    """Match and verify the pairs (a pair file or a list) not matched yet, in chunks: memory
    holds one chunk of names and the database's pair ids (8 bytes a matched pair). Returns
    the number of pairs asked for."""
    dev = options.device(config.device)
    reader = Database(db)
    ids, done = reader.image_ids(), np.sort(reader.matched_pair_ids())
    total = new = 0
    for chunk in _pair_chunks(pairs, MATCH_CHUNK):
        total += len(chunk)
        new += int((~_is_done(chunk, ids, done)).sum())
    log.info(
        "matching %s/%s candidate pairs (%s done before)",
        f"{new:,}",
        f"{total:,}",
        f"{total - new:,}",
    )
    with progress_bar("matching pairs", total=new, unit="pairs") as advance:
        for chunk in _pair_chunks(pairs, max(MATCH_CHUNK, new // 20)):
            todo = [p for p, d in zip(chunk, _is_done(chunk, ids, done), strict=True) if not d]
            match(db, todo, config, dev)
            advance(len(todo))
    return total


def pairs_done(db: Path) -> Callable[[list[tuple[str, str]]], np.ndarray]:
    """Which pairs of a list the database has a matches row for, as it is now."""
    reader = Database(db)
    ids, done = reader.image_ids(), np.sort(reader.matched_pair_ids())
    return lambda chunk: _is_done(chunk, ids, done)


def _pair_chunks(pairs: Path | list[tuple[str, str]], size: int) -> Iterator[list[tuple[str, str]]]:
    if isinstance(pairs, Path):
        yield from read_pair_file(pairs, size)
    else:
        yield from (pairs[i : i + size] for i in range(0, len(pairs), size))


def _is_done(chunk: list[tuple[str, str]], ids: dict[str, int], done: np.ndarray) -> np.ndarray:
    """Which pairs of a chunk the database has a matches row for (also an empty one)."""
    a = np.array([ids.get(x, -1) for x, _ in chunk], np.int64)
    b = np.array([ids.get(y, -1) for _, y in chunk], np.int64)
    if not len(done):
        return np.zeros(len(chunk), bool)
    keys = MAX_IMAGES * np.minimum(a, b) + np.maximum(a, b)
    found = done[np.searchsorted(done, keys).clip(max=len(done) - 1)] == keys
    done_here: np.ndarray = (a >= 0) & (b >= 0) & found
    return done_here


def _chunks(items: list[Any], size: int) -> list[list[Any]]:
    """Work in pieces so that progress shows (each pycolmap call is opaque)."""
    return [items[i : i + size] for i in range(0, len(items), size)] or [[]]


def scene_images(scene: Scene) -> pd.DataFrame:
    """The scene's downloaded images, one row per file."""
    if not scene.images.exists():
        raise UsageError(f"{scene.images} is missing: crawl, import-folder or synth a scene first")
    images = scene.read_images()
    images = images[images["status"] == "ok"].drop_duplicates("local_path").reset_index(drop=True)
    missing = ~images["local_path"].map(lambda p: (scene.root / p).is_file())
    if missing.any():
        log.warning("%d/%d images are not on disk; left out", missing.sum(), len(images))
    return images[~missing].reset_index(drop=True)


def reject_unread(
    images: pd.DataFrame, extracted: set[str]
) -> tuple[pd.DataFrame, list[dict[str, str]]]:
    """COLMAP skips files it can't read (corrupt, truncated): record them, go on without."""
    bad = ~images["local_path"].isin(extracted)
    rejected = [
        {"image_id": iid, "reason": "COLMAP could not read it (corrupt or truncated file?)"}
        for iid in images.loc[bad, "image_id"]
    ]
    for r in rejected:
        log.warning("left out %s: %s", r["image_id"], r["reason"])
    return images[~bad].reset_index(drop=True), rejected
