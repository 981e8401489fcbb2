"""The numbers of a report: per-scene and per-set tables, and the paper's match baselines."""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pandas as pd

from doppel_data.stages.report import paper

BASELINES = {
    "matches": "#matches: the number of verified matches",
    "ratio": "%matches: verified matches / keypoints of the image with fewer",
}


def scores(df: pd.DataFrame) -> dict[str, np.ndarray]:
    """Each baseline's score per pair: higher means "same surface"."""
    kp = np.minimum(df["n_kp_a"].to_numpy(float), df["n_kp_b"].to_numpy(float))
    inliers = df["n_inliers"].to_numpy(float)
    ratio = np.divide(inliers, kp, out=np.zeros_like(inliers), where=kp > 0)
    return {"matches": inliers, "ratio": ratio}


def _num(x: float) -> float | None:
    return None if x is None or (isinstance(x, float) and math.isnan(x)) else round(float(x), 4)


def _mean(values: list[float | None]) -> float | None:
    """The mean of per-scene figures (none when no scene has one), rounded as _num rounds."""
    defined = [v for v in values if v is not None]
    return _num(float(np.mean(np.asarray(defined, dtype=float)))) if defined else None


def table(df: pd.DataFrame) -> dict:
    """images, pairs, positives, negatives, mean and 95th-percentile verified matches."""
    inl = df["n_inliers"].to_numpy(float)
    return {
        "images": int(pd.concat([df["image_a"], df["image_b"]]).nunique()),
        "pairs": len(df),
        "positives": int((df["label"] == 1).sum()),
        "negatives": int((df["label"] == 0).sum()),
        "mean_matches": _num(inl.mean()) if len(inl) else None,
        "p95_matches": _num(np.percentile(inl, 95)) if len(inl) else None,
    }


def scene_metrics(
    df: pd.DataFrame, score: Callable[[pd.DataFrame], np.ndarray]
) -> dict[str, tuple[float, float] | None]:
    """AP and ROC AUC (in %) of ``score`` in each scene, by scene name; None where a scene
    has one label only: the scores are undefined there. (The report's baselines and each
    matcher's share it.)"""
    from sklearn.metrics import average_precision_score, roc_auc_score

    out: dict[str, tuple[float, float] | None] = {}
    for scene, g in df.groupby("scene", sort=True):
        y = g["label"].to_numpy(int)
        if len(np.unique(y)) < 2:
            out[str(scene)] = None
            continue
        s = score(g)
        out[str(scene)] = (100 * average_precision_score(y, s), 100 * roc_auc_score(y, s))
    return out


def _score(df: pd.DataFrame, name: str) -> np.ndarray:
    return scores(df)[name]


def baseline(df: pd.DataFrame) -> dict:
    """AP and ROC AUC (in %) of both baselines, per scene and averaged over scenes; None where
    a scene (or the whole set) has one label only: the scores are undefined there."""
    from sklearn.metrics import average_precision_score, roc_auc_score

    out = {}
    for name in BASELINES:
        per_scene: dict[str, dict[str, float | None]] = {
            scene: {"ap": _num(m[0]), "roc_auc": _num(m[1])} if m else {"ap": None, "roc_auc": None}
            for scene, m in scene_metrics(df, functools.partial(_score, name=name)).items()
        }
        defined = [v for v in per_scene.values() if v["ap"] is not None]
        y = df["label"].to_numpy(int)
        pooled = len(np.unique(y)) == 2
        out[name] = {
            "per_scene": per_scene,
            "ap_mean": _mean([v["ap"] for v in defined]),
            "roc_auc_mean": _mean([v["roc_auc"] for v in defined]),
            "ap_pooled": _num(100 * average_precision_score(y, scores(df)[name]))
            if pooled
            else None,
            "roc_auc_pooled": _num(100 * roc_auc_score(y, scores(df)[name])) if pooled else None,
            "scenes_scored": len(defined),
        }
    return out


def summarize(sets: dict[str, pd.DataFrame]) -> dict:
    """Everything the report shows, as plain JSON-able numbers."""
    report: dict[str, Any] = {
        "sets": {},
        "paper_baselines": paper.BASELINES,
        "baseline_definitions": BASELINES,
    }
    for name, df in sets.items():
        report["sets"][name] = {
            "totals": table(df),
            "scenes": {str(s): table(g) for s, g in df.groupby("scene", sort=True)},
            "baselines": baseline(df) if len(df) else None,
        }
    report["totals"] = totals(list(sets.values()))
    return report


def totals(frames: list[pd.DataFrame]) -> dict:
    """:func:`table` over every set at once, concatenating only the columns it reads."""
    cols = ["scene", "image_a", "image_b", "label", "n_inliers"]
    every = pd.concat([f[cols] for f in frames], ignore_index=True)
    return {**table(every), "scenes": int(every["scene"].nunique())}
