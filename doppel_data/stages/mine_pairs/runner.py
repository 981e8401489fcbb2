"""Stage 2, ``doppel-data mine-pairs``: COLMAP matches -> labelled pairs, mislabels flagged.

Reads ``images.parquet`` (from crawl, import-folder or synth), fills the scene's COLMAP
database (keyed by its settings: :func:`doppel_data.colmap.features.use_database`), writes
``pairs.parquet`` (one row per pair with at least one raw match), then runs the mislabel filter
(``suspicious.parquet``). A rerun extracts no image twice and matches no pair twice: new
images are matched against the rest.
"""

from __future__ import annotations

import itertools
import logging
from collections.abc import Iterable
from pathlib import Path

import pandas as pd

from doppel_data import registry
from doppel_data.colmap import evidence, options
from doppel_data.colmap.database import Database
from doppel_data.colmap.features import (
    extract_missing,
    match_missing,
    reject_unread,
    scene_images,
    use_database,
    write_pair_file,
)
from doppel_data.config import digest
from doppel_data.errors import UsageError
from doppel_data.labels import decisions
from doppel_data.labels.pairs import label_pairs
from doppel_data.scene import schemas
from doppel_data.scene.files import write_frame
from doppel_data.scene.folder import Scene
from doppel_data.stages.mine_pairs import cluster, knn, retrieval
from doppel_data.stages.mine_pairs.config import MineConfig

log = logging.getLogger(__name__)


def candidates_file(config: MineConfig, scene: Scene, names: list[str]) -> Path:
    """The pairs to match, written before matching (``colmap/candidates-<key>.txt``) and
    keyed by what chose them: a rerun (or a resume after a crash) matches from the file
    without retrieval; other settings or other images write a new one."""
    exhaustive = len(names) <= config.exhaustive_max
    settings = options.database_settings(config)
    key = digest(
        {
            "method": "exhaustive" if exhaustive else "retrieval",
            "names": digest(names),
            "k": None if exhaustive else config.k,
            "database": options.settings_fingerprint(settings),
            "retrieval": None if exhaustive else retrieval.SETTINGS,
        }
    )
    path = scene.colmap_dir / f"candidates-{key}.txt"
    if path.is_file():
        log.info("candidate pairs from %s (written by an earlier run)", path.name)
        return path
    for old in scene.colmap_dir.glob("candidates-*.txt"):
        old.unlink()  # chosen under other settings or for other images
    pairs: Iterable[tuple[str, str]]
    if exhaustive:
        pairs = itertools.combinations(names, 2)  # names are sorted: each pair is too
    else:
        log.info(
            "%d images > --exhaustive-max %d: retrieval, top %d",
            len(names),
            config.exhaustive_max,
            config.k,
        )
        found = retrieval.candidate_pairs(scene.database, names, config.k)
        pairs = ((names[i], names[j]) for i, j in found.tolist())
    count = write_pair_file(path, pairs)
    log.info("%s candidate pairs written to %s", f"{count:,}", path.name)
    return path


def run(config: MineConfig, scene: Scene) -> registry.Made:
    """Mine one scene folder; returns ``pairs.parquet``."""
    images = scene_images(scene)
    if len(images) < 2:
        raise UsageError(f"{scene.root}: {len(images)} usable images; a scene needs at least 2")
    use_database(config, scene.database, owner=True)
    names = sorted(images["local_path"])
    if config.executor == "ray":
        extracted = cluster.extract(config, scene, names)
    else:
        extracted = extract_missing(config, scene.database, scene.root, names)
    images, rejected = reject_unread(images, extracted)
    if len(images) < 2:
        raise UsageError(f"{scene.root}: {len(images)} readable images; a scene needs at least 2")
    names = sorted(images["local_path"])
    candidates = candidates_file(config, scene, names)
    if config.executor == "ray":
        n_candidates = cluster.match(config, scene, candidates)
    else:
        n_candidates = match_missing(config, scene.database, candidates)
    review = decisions.read(scene)  # a person's decisions: labels change, nothing is re-matched
    raw = evidence.with_evidence(
        Database(scene.database).pairs(), scene.database, config.min_inliers
    )
    pairs = build_pairs(scene.name, decisions.apply_images(images, review), raw, config.min_inliers)
    pairs = decisions.apply_pairs(pairs, review)
    write_frame(pairs, schemas.PAIRS_MINED, scene.pairs)
    judged = knn.write_suspicious(config, scene, pairs)
    counts = summary(scene, pairs, len(names), n_candidates, judged.frame)
    counts["label_noise"] = judged.summary["label_noise"]
    counts["review"] = review.counts()
    return registry.Made(scene.pairs, {**counts, "rejected_images": rejected})


def build_pairs(
    scene: str, images: pd.DataFrame, raw: pd.DataFrame, min_inliers: int
) -> pd.DataFrame:
    by_name = images.set_index("local_path")
    return label_pairs(scene, raw, by_name["image_id"], by_name["direction"], min_inliers)


def summary(
    scene: Scene, pairs: pd.DataFrame, n_images: int, n_candidates: int, suspicious: pd.DataFrame
) -> dict:
    v = pairs[pairs["verified"]]
    counts = {
        "images": n_images,
        "candidate_pairs": n_candidates,
        "pairs_with_matches": len(pairs),
        "verified": len(v),
        "positives": int((v["label"] == 1).sum()),
        "negatives": int((v["label"] == 0).sum()),
        "flagged_images": int(suspicious["flagged"].sum()),
    }
    log.info(
        "%s: %d images, %s candidate pairs, %s verified: %s positives, %s negatives; "
        "%d images flagged",
        scene.name,
        n_images,
        f"{n_candidates:,}",
        f"{len(v):,}",
        f"{counts['positives']:,}",
        f"{counts['negatives']:,}",
        counts["flagged_images"],
    )
    return counts
