"""Stage 2, ``doppel-data mine-pairs``: COLMAP matches -> labelled pairs, mislabels flagged.

Reads ``SCENE_DIR/images.parquet`` (from crawl, import-folder or synth), keeps the database at
``SCENE_DIR/colmap/database.db`` and writes ``SCENE_DIR/pairs.parquet`` (one row per pair
with at least one raw match), then runs the KNN filter (``suspicious.parquet``). A rerun
extracts no image twice and matches no pair twice: new images are matched against the rest.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pycolmap

from doppel_data import schemas
from doppel_data.config import option
from doppel_data.directions import LABELS, opposite
from doppel_data.errors import UsageError
from doppel_data.mine import colmap, knn, retrieval
from doppel_data.parquet_io import write_json, write_table
from doppel_data.progress import progress_bar

log = logging.getLogger(__name__)

PAIRS_SCHEMA = schemas.PAIRS
EXTRACT_CHUNK = 64  # images a pycolmap call
MATCH_CHUNK = 2000  # pairs a pycolmap call, at least


@dataclass(kw_only=True)
class ColmapConfig:
    """Feature extraction and verification: mine-pairs, flip and megadepth share them."""

    device: str = option("auto", help="auto, cpu or cuda (needs a CUDA build of pycolmap).")
    max_image_size: int = option(1024, help="Images are resized to this longest side for SIFT.")
    max_num_features: int = option(8192, help="SIFT features per image at most.")
    min_inliers: int = option(15, help="Verified when a pair has at least this many inliers.")


@dataclass(kw_only=True)
class MineConfig(ColmapConfig, knn.FilterConfig):
    """Pair selection, on top of the COLMAP and filter settings."""

    exhaustive_max: int = option(
        300, help="Match all pairs up to this many images; retrieval above."
    )
    k: int = option(50, help="Retrieval: candidate partners per image.")


def scene_images(scene_dir: Path) -> pd.DataFrame:
    """The scene's downloaded images, one row per file."""
    path = scene_dir / "images.parquet"
    if not path.exists():
        raise UsageError(f"{path} is missing: crawl, import-folder or synth a scene first")
    images = pd.read_parquet(path)
    images = images[images["status"] == "ok"].drop_duplicates("local_path").reset_index(drop=True)
    missing = ~images["local_path"].map(lambda p: (scene_dir / p).is_file())
    if missing.any():
        log.warning("%d/%d images are not on disk; left out", missing.sum(), len(images))
    return images[~missing].reset_index(drop=True)


def reject_unread(images: pd.DataFrame, extracted: set[str]) -> tuple[pd.DataFrame, list[dict]]:
    """COLMAP skips files it can't read (corrupt, truncated): record them, go on without."""
    bad = ~images["local_path"].isin(extracted)
    rejected = [
        {"image_id": iid, "reason": "COLMAP could not read it (corrupt or truncated file?)"}
        for iid in images.loc[bad, "image_id"]
    ]
    for r in rejected:
        log.warning("left out %s: %s", r["image_id"], r["reason"])
    return images[~bad].reset_index(drop=True), rejected


def candidate_pairs(config: MineConfig, db: Path, names: list[str]) -> list[tuple[str, str]]:
    if len(names) <= config.exhaustive_max:
        return [tuple(sorted(p)) for p in itertools.combinations(names, 2)]
    log.info("%d images > --exhaustive-max %d: retrieval, top %d", len(names),
             config.exhaustive_max, config.k)  # fmt: skip
    return retrieval.top_k_pairs(retrieval.vlad(db, names), names, config.k)


def pair_label(a: str | None, b: str | None) -> int | None:
    """1 same direction, 0 opposite, None otherwise (unlabelled, or e.g. north vs east)."""
    if a is None or b is None or a not in LABELS or b not in LABELS:
        return None
    if a == b:
        return 1
    return 0 if opposite(a) == b else None


def run(config: MineConfig, scene_dir: Path) -> Path:
    """Mine one scene folder; returns ``pairs.parquet``."""
    images = scene_images(scene_dir)
    if len(images) < 2:
        raise UsageError(f"{scene_dir}: {len(images)} usable images; a scene needs at least 2")
    db = scene_dir / "colmap" / "database.db"
    extracted = extract_missing(config, db, scene_dir, sorted(images["local_path"]))
    images, rejected = reject_unread(images, extracted)
    if len(images) < 2:
        raise UsageError(f"{scene_dir}: {len(images)} readable images; a scene needs at least 2")
    names = sorted(images["local_path"])
    candidates = candidate_pairs(config, db, names)
    match_missing(config, db, candidates)
    pairs = build_pairs(scene_dir.name, images, colmap.read_pairs(db), config.min_inliers)
    out = scene_dir / "pairs.parquet"
    write_table(pa.Table.from_pandas(pairs, schema=PAIRS_SCHEMA, preserve_index=False), out)
    knn.run(config, scene_dir)
    summary(scene_dir, pairs, len(names), len(candidates), rejected, config)
    return out


def extract_missing(config: ColmapConfig, db: Path, image_dir: Path, names: list[str]) -> set[str]:
    """SIFT for the names not in the database yet; returns every name that has features."""
    dev = colmap.device(config.device)
    colmap.quiet()
    db.parent.mkdir(parents=True, exist_ok=True)
    have = colmap.existing_names(db)
    todo = [n for n in names if n not in have]
    log.info("extracting %d/%d images (%d already in the database)", len(todo), len(names),
             len(names) - len(todo))  # fmt: skip
    opts = colmap.extraction_options(config.max_image_size, config.max_num_features)
    with progress_bar("extracting SIFT", total=len(todo)) as advance:
        for chunk in _chunks(todo, EXTRACT_CHUNK):
            colmap.extract(db, image_dir, chunk, opts, dev)
            advance(len(chunk))
    return colmap.existing_names(db)


def match_missing(config: ColmapConfig, db: Path, candidates: list[tuple[str, str]]) -> None:
    """Match and verify the candidate name pairs not matched yet."""
    dev = colmap.device(config.device)
    done = colmap.matched_pairs(db)
    new = [p for p in candidates if p not in done]
    log.info("matching %s/%s candidate pairs (%s done before)", f"{len(new):,}",
             f"{len(candidates):,}", f"{len(candidates) - len(new):,}")  # fmt: skip
    size = max(MATCH_CHUNK, len(new) // 20)
    with progress_bar("matching pairs", total=len(new)) as advance:
        for chunk in _chunks(new, size):
            colmap.match(db, chunk, config.max_num_features, dev)
            advance(len(chunk))


def _chunks(items: list, size: int) -> list[list]:
    """Work in pieces so that progress shows (each pycolmap call is opaque)."""
    return [items[i : i + size] for i in range(0, len(items), size)] or [[]]


def build_pairs(
    scene: str, images: pd.DataFrame, raw: pd.DataFrame, min_inliers: int
) -> pd.DataFrame:
    by_name = images.set_index("local_path")
    ids, dirs = (
        by_name["image_id"],
        by_name["direction"].astype(object).where(by_name["direction"].notna(), None),
    )
    raw = raw[raw["name_a"].isin(ids.index) & raw["name_b"].isin(ids.index)].copy()
    raw["image_a"], raw["image_b"] = raw["name_a"].map(ids), raw["name_b"].map(ids)
    swap = raw["image_a"] > raw["image_b"]
    for x, y in (("image_a", "image_b"), ("n_kp_a", "n_kp_b"), ("name_a", "name_b")):
        raw.loc[swap, [x, y]] = raw.loc[swap, [y, x]].to_numpy()
    raw["direction_a"], raw["direction_b"] = raw["name_a"].map(dirs), raw["name_b"].map(dirs)
    raw["label"] = [
        pair_label(a, b) for a, b in zip(raw["direction_a"], raw["direction_b"], strict=True)
    ]
    raw["label"] = raw["label"].astype("Int8")
    raw["verified"] = raw["n_inliers"] >= min_inliers
    raw["suspicious"] = False
    raw["scene"] = scene
    return raw.sort_values(["image_a", "image_b"])[PAIRS_SCHEMA.names].reset_index(drop=True)


def summary(scene_dir: Path, pairs: pd.DataFrame, n_images: int, n_candidates: int,
            rejected: list[dict], config: MineConfig) -> None:  # fmt: skip
    v = pairs[pairs["verified"]]
    counts = {
        "images": n_images, "candidate_pairs": n_candidates, "pairs_with_matches": len(pairs),
        "verified": len(v), "positives": int((v["label"] == 1).sum()),
        "negatives": int((v["label"] == 0).sum()),
        "flagged_images": int(pd.read_parquet(scene_dir / "suspicious.parquet")["flagged"].sum()),
        "rejected_images": rejected, "config": dataclasses.asdict(config),
        "pycolmap": pycolmap.__version__,
    }  # fmt: skip
    log.info(
        "%s: %d images, %s candidate pairs, %s verified: %s positives, %s negatives; "
        "%d images flagged", scene_dir.name, n_images, f"{n_candidates:,}", f"{len(v):,}",
        f"{counts['positives']:,}", f"{counts['negatives']:,}", counts["flagged_images"],
    )  # fmt: skip
    write_json(scene_dir / "mine.done.json", counts)
