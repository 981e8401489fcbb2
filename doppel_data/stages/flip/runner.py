"""Stage 3a, ``doppel-data flip``: mirrored negatives from positive pairs (training only).

For each sampled verified positive pair, one side (drawn with the seed and recorded) is
mirrored into ``flip/images/`` (:mod:`doppel_data.colmap.mirror`), the new pair is matched in
the scene's own database, under the settings it was mined with (taken from the database's
stamp; an explicit flag that differs is refused), and written to ``flip/pairs.parquet`` with
``source = "flip"``, ``flipped`` and ``label = 0``.
"""

from __future__ import annotations

import logging
from pathlib import Path

import pandas as pd
import pyarrow as pa

from doppel_data import registry
from doppel_data.colmap.features import stamped, use_database
from doppel_data.colmap.mirror import match_id_pairs, mirror_pairs, with_counts
from doppel_data.config import fingerprint
from doppel_data.sampling import sample, scene_rng
from doppel_data.scene import schemas
from doppel_data.scene.files import write_table
from doppel_data.scene.folder import Scene
from doppel_data.stages.flip.config import FlipConfig

log = logging.getLogger(__name__)


def run(config: FlipConfig, scene: Scene) -> registry.Made:
    """Mirror and match one mined scene; returns ``flip/pairs.parquet``."""
    registry.require_pairs(scene)
    config = stamped(config, scene.database)
    use_database(config, scene.database, owner=False)
    pairs = scene.read_pairs()
    rng = scene_rng(config.seed, scene.name)
    usable = pairs[(pairs["label"] == 1) & pairs["verified"] & ~pairs["suspicious"]]
    pos = sample(usable, config.max_pairs, rng)
    neg, path_of, n_mirrored = mirror_pairs(scene, pos, scene.read_images(), rng)
    match_id_pairs(config, scene, neg, path_of)
    assert config.min_inliers is not None  # filled by stamped()
    out = flip_pairs(scene.name, neg, scene.database, path_of, config.min_inliers)
    write_table(
        pa.Table.from_pandas(out, schema=schemas.FLIP_PAIRS, preserve_index=False), scene.flip_pairs
    )
    verified = int(out["verified"].sum())
    log.info(
        "%s: mirrored %d/%d positives (%d images); %d/%d still verify (hard negatives)",
        scene.name,
        len(out),
        int((pairs["label"] == 1).sum()),
        n_mirrored,
        verified,
        len(out),
    )
    summary = {"pairs": len(out), "verified": verified}
    return registry.Made(scene.flip_pairs, summary, settings=fingerprint(config))  # stamped


def flip_pairs(
    scene: str, pos: pd.DataFrame, db: Path, path_of: dict[str, str], min_inliers: int
) -> pd.DataFrame:
    """The sampled pairs with the counts of their mirrored version."""
    cols = ["image_a", "image_b", "direction_a", "direction_b", "flipped"]
    out = with_counts(pos[cols], db, path_of, min_inliers)
    out["label"] = pd.array([0] * len(out), dtype="Int8")
    out["scene"], out["source"] = scene, "flip"
    return out[schemas.FLIP_PAIRS.names].reset_index(drop=True)
