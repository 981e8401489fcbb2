"""Extract and match only what a database lacks, under the settings it was filled with.

A database is keyed by its settings (:func:`use_database`): the stage that owns it (mine-pairs
for a scene, megadepth for its scenes) moves a database filled under other settings aside to
``colmap/database-<fingerprint>.db`` and starts (or takes back) the one of its own settings;
a stage that adds to another's database (flip) refuses, naming the flag that differs. So a
flip pair and a natural pair of one scene are always verified under the same rules.
"""

from __future__ import annotations

import logging
import tempfile
from pathlib import Path
from typing import Any

from doppel_data.colmap import options
from doppel_data.colmap.database import Database, write_stamp
from doppel_data.colmap.options import ColmapConfig
from doppel_data.config import flag_name
from doppel_data.errors import UsageError
from doppel_data.progress import progress_bar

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
                diff = _differences({"min_inliers": stamp.get("min_inliers")},
                                    {"min_inliers": config.min_inliers})  # fmt: skip
                _refuse(db, diff)
            write_stamp(db, want)
        return
    old = stamp or {"fingerprint": "unstamped", "settings": {}}
    diff = _differences(old["settings"], settings) if stamp else ["made by an older version"]
    if not owner:
        _refuse(db, diff)
    aside = archived(db, old["fingerprint"])
    db.replace(aside)
    log.warning("%s was filled under other COLMAP settings (%s): kept as %s", db,
                "; ".join(diff), aside.name)  # fmt: skip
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
        db, image_dir, image_names=names, camera_mode=pycolmap.CameraMode.PER_IMAGE,
        reader_options=pycolmap.ImageReaderOptions(), extraction_options=opts, device=dev,
    )  # fmt: skip


def match(db: Path, pairs: list[tuple[str, str]], config: ColmapConfig, dev: Any) -> None:
    """Match and verify a list of name pairs (one pycolmap call)."""
    import pycolmap

    if not pairs:
        return
    with tempfile.NamedTemporaryFile("w", suffix=".txt", delete=False) as f:
        f.write("".join(f"{a} {b}\n" for a, b in pairs))
        pair_file = f.name
    try:
        pairing = pycolmap.ImportedPairingOptions()
        pairing.match_list_path = pair_file
        pycolmap.match_image_pairs(
            db, matching_options=options.matching_options(config), pairing_options=pairing,
            verification_options=options.verification_options(), device=dev,
        )  # fmt: skip
    finally:
        Path(pair_file).unlink(missing_ok=True)


def extract_missing(config: ColmapConfig, db: Path, image_dir: Path, names: list[str]) -> set[str]:
    """SIFT for the names not in the database yet; returns every name that has features."""
    dev = options.device(config.device)
    options.quiet()
    have = Database(db).extracted()
    todo = [n for n in names if n not in have]
    log.info("extracting %d/%d images (%d already in the database)", len(todo), len(names),
             len(names) - len(todo))  # fmt: skip
    opts = options.extraction_options(config)
    with progress_bar("extracting SIFT", total=len(todo)) as advance:
        for chunk in _chunks(todo, EXTRACT_CHUNK):
            extract(db, image_dir, chunk, opts, dev)
            advance(len(chunk))
    return Database(db).extracted()


def match_missing(config: ColmapConfig, db: Path, candidates: list[tuple[str, str]]) -> None:
    """Match and verify the candidate name pairs not matched yet."""
    dev = options.device(config.device)
    done = Database(db).matched_pairs()
    new = [p for p in candidates if p not in done]
    log.info("matching %s/%s candidate pairs (%s done before)", f"{len(new):,}",
             f"{len(candidates):,}", f"{len(candidates) - len(new):,}")  # fmt: skip
    size = max(MATCH_CHUNK, len(new) // 20)
    with progress_bar("matching pairs", total=len(new)) as advance:
        for chunk in _chunks(new, size):
            match(db, chunk, config, dev)
            advance(len(chunk))


def _chunks(items: list, size: int) -> list[list]:
    """Work in pieces so that progress shows (each pycolmap call is opaque)."""
    return [items[i : i + size] for i in range(0, len(items), size)] or [[]]
