"""The paper's #matches and %matches baselines for every matcher with files for the test set.

Computed as the paper does: a pair's matches with confidence above 0.8 that survive a
fundamental-matrix RANSAC (3 px, confidence 0.99, seeded) are its #matches; %matches is that
count over all the matches the file holds. AP and ROC AUC per test scene, then their mean,
beside the paper's column of the same matcher (SIFT for ``colmap``, LoFTR for ``loftr``;
SuperGlue and D2-Net are the paper's only: we run neither).
"""

from __future__ import annotations

import functools
import logging
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from doppel_data.publish.match_counts import counts, match_index
from doppel_data.publish.matcher_names import MATCHERS
from doppel_data.stages.report import paper
from doppel_data.stages.report.metrics import scene_metrics

log = logging.getLogger(__name__)

PAPER_COLUMN = {"colmap": "sift", "loftr": "loftr", "superglue": "superglue", "d2net": "d2net"}
PAPER_ONLY = ("superglue", "d2net")


def _column(df: pd.DataFrame, col: str) -> np.ndarray:
    return df[col].to_numpy(float)


def _metrics(df: pd.DataFrame) -> dict[str, Any]:
    per_scene: dict[str, dict[str, float | None]] = {}
    for key, col in (("matches", "n_matches"), ("ratio", "pct_matches")):
        for scene, m in scene_metrics(df, functools.partial(_column, col=col)).items():
            cells = per_scene.setdefault(scene, {})
            cells[f"ap_{key}"] = round(m[0], 2) if m else None
            cells[f"roc_auc_{key}"] = round(m[1], 2) if m else None
    means = {}
    for key in ("ap_matches", "ap_ratio", "roc_auc_matches", "roc_auc_ratio"):
        values = [float(v) for c in per_scene.values() if (v := c[key]) is not None]
        means[key] = round(float(np.mean(values)), 2) if values else None
    return {"per_scene": per_scene, "mean": means}


def _paper(column: str | None, names: dict[str, str], scenes: list[str]) -> dict[str, Any]:
    """The paper's AP of a matcher: mean over its 16 test scenes, and per scene of ours."""
    if column is None:
        return {"ap_matches": None, "ap_ratio": None, "per_scene": {}}
    rows = {r["paper_name"]: r for r in paper.scenes() if r["split"] == "test"}
    mean = {}
    for key, suffix in (("ap_matches", "n"), ("ap_ratio", "pct")):
        values = [
            float(r[f"ap_{column}_{suffix}"])
            for r in rows.values()
            if r[f"ap_{column}_{suffix}"] is not None
        ]
        mean[key] = round(float(np.mean(values)), 1) if values else None
    per_scene = {
        s: {
            "ap_matches": rows[names[s]][f"ap_{column}_n"],
            "ap_ratio": rows[names[s]][f"ap_{column}_pct"],
        }
        for s in scenes
        if names.get(s) in rows
    }
    return {**mean, "per_scene": per_scene}


def baselines(manifest_dir: Path, test: pd.DataFrame, names: dict[str, str]) -> dict[str, Any]:
    """Per matcher with test files: ours per scene and mean, and the paper's."""
    out: dict[str, Any] = {}
    scenes = sorted(test["scene"].unique()) if len(test) else []
    for matcher in MATCHERS:
        files = match_index(manifest_dir, matcher, test) if len(test) else None
        if files is None:
            continue
        ours = _metrics(counts(test, files, matcher))
        out[matcher] = {**ours, "paper": _paper(PAPER_COLUMN.get(matcher), names, scenes)}
    for name in PAPER_ONLY:
        out[name] = {"per_scene": {}, "mean": None, "paper": _paper(name, names, scenes)}
    return out
