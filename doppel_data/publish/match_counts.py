"""The paper's #matches and %matches of a matcher's files: a pair's matches with confidence
above 0.8 that survive a fundamental-matrix RANSAC (3 px, confidence 0.99, seeded) are its
#matches; %matches is that count over all the matches the file holds. What the report's
baselines and evaluate's are computed from (``doppel-data matches`` writes the files and the
manifest's ``matches_<matcher>.parquet`` index).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pandas as pd

from doppel_data.progress import progress_bar

log = logging.getLogger(__name__)

CONF, RANSAC_PX, RANSAC_CONFIDENCE, SEED = 0.8, 3.0, 0.99, 0


def verified(kpt0: np.ndarray, kpt1: np.ndarray, conf: np.ndarray) -> int:
    """Matches above the confidence that a fundamental matrix explains (0 under 8)."""
    import pycolmap

    keep = conf > CONF
    if keep.sum() < 8:
        return 0
    options = pycolmap.RANSACOptions(
        max_error=RANSAC_PX, confidence=RANSAC_CONFIDENCE, random_seed=SEED
    )
    found = pycolmap.estimate_fundamental_matrix(
        kpt0[keep].astype(np.float64), kpt1[keep].astype(np.float64), options
    )
    return 0 if not found else int(np.sum(found["inlier_mask"]))


def match_index(manifest_dir: Path, matcher: str, test: pd.DataFrame) -> dict[str, str] | None:
    """pair_id -> match file of every test pair, or None when the matcher lacks any."""
    path = manifest_dir / f"matches_{matcher}.parquet"
    if not path.is_file():
        return None
    index = pd.read_parquet(path, columns=["pair_id", "file"])
    files = dict(zip(index["pair_id"], index["file"], strict=True))
    if any(p not in files or not Path(files[p]).is_file() for p in test["pair_id"]):
        log.info("%s: match files do not cover the test set; left out of the baselines", matcher)
        return None
    return files


def counts(test: pd.DataFrame, files: dict[str, str], matcher: str) -> pd.DataFrame:
    """``test`` with each pair's ``n_matches`` and ``pct_matches`` from its match file."""
    n, pct = [], []
    with progress_bar(f"baselines ({matcher})", total=len(test), unit="pairs") as advance:
        for pair_id in test["pair_id"]:
            m = np.load(files[pair_id], allow_pickle=True).item()  # the official format
            k = verified(np.asarray(m["kpt0"]), np.asarray(m["kpt1"]), np.asarray(m["conf"]))
            n.append(k)
            pct.append(k / len(m["conf"]) if len(m["conf"]) else 0.0)
            advance(1)
    return test.assign(n_matches=n, pct_matches=pct)
