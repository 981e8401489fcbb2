"""What every MegaDepth-style scene ends with: its positives mirrored into negatives, both
matched with pycolmap, written as ``pairs.parquet`` (``source = "megadepth"``)."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa

from doppel_data.colmap.features import use_database
from doppel_data.colmap.mirror import match_id_pairs, mirror_pairs, with_counts
from doppel_data.scene import schemas
from doppel_data.scene.files import write_table
from doppel_data.scene.folder import Scene
from doppel_data.stages.megadepth.config import MegaDepthConfig

log = logging.getLogger(__name__)


def in_range(config: MegaDepthConfig, pairs: pd.DataFrame) -> pd.DataFrame:
    """The pairs whose overlap is in ``--overlap``, both ends included."""
    lo, hi = config.overlap
    return pairs[(pairs["overlap"] >= lo) & (pairs["overlap"] <= hi)]


def write_pairs(
    config: MegaDepthConfig,
    scene: str,
    pos: pd.DataFrame,
    images: pd.DataFrame,
    rng: np.random.Generator,
    scene_dir: Path,
) -> dict[str, int]:
    """The positives ``pos`` (``image_a``, ``image_b``, ``overlap``; photos of the scene's
    written ``images``) and their mirrors, matched, into ``pairs.parquet``; their counts."""
    folder = Scene(scene_dir)
    use_database(config, folder.database, owner=True)
    neg, path_of, _ = mirror_pairs(folder, pos, images, rng)
    pos = pos.assign(flipped=None)
    both = pd.concat([pos.assign(label=1), neg.assign(label=0)], ignore_index=True)
    match_id_pairs(config, folder, both, path_of)
    out = _with_counts(scene, both, folder.database, path_of, config.min_inliers)
    write_table(
        pa.Table.from_pandas(out, schema=schemas.MEGADEPTH_PAIRS, preserve_index=False),
        folder.pairs,
    )
    verified = out.groupby("label")["verified"].sum()
    log.info(
        "%s: %d positives (overlap %.2f-%.2f), %d mirrored negatives; verified %d and %d",
        scene,
        len(pos),
        *config.overlap,
        len(neg),
        verified.get(1, 0),
        verified.get(0, 0),
    )
    return {"positives": len(pos), "negatives": len(neg)}


def _with_counts(
    scene: str, both: pd.DataFrame, db: Path, path_of: dict[str, str], min_inliers: int
) -> pd.DataFrame:
    out = with_counts(both, db, path_of, min_inliers)
    out["label"] = out["label"].astype("Int8")
    out["direction_a"] = out["direction_b"] = None
    out["scene"], out["source"] = scene, "megadepth"
    return out[schemas.MEGADEPTH_PAIRS.names].reset_index(drop=True)
