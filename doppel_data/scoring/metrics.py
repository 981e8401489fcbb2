"""AP and ROC AUC of pair scores, with bootstrap intervals that resample pairs within each
scene: the figures ``evaluate`` reports (docs/evaluate.md).

The point figures are scikit-learn's own (``average_precision_score``, ``roc_auc_score``).
The bootstrap recomputes them thousands of times, so it uses :func:`average_precision` and
:func:`roc_auc`, the same definitions in a few array operations (equal to scikit-learn's:
tested). A replicate draws each scene's pairs with replacement, as many as it has, with one
seeded generator, and every model is scored on the same draw: the paired difference of two
models is taken replicate by replicate. An interval is the 2.5th and 97.5th percentiles of
the replicates (percentile bootstrap); a replicate in which a scene's draw holds one label
only gives that scene no figure (it is left out of that scene's percentiles and of that
replicate's mean over scenes).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from scipy.stats import rankdata

from doppel_data.progress import progress_bar

LEVEL = 0.95


def average_precision(y: np.ndarray, s: np.ndarray) -> float:
    """AP as scikit-learn defines it: sum over thresholds (distinct scores, descending) of
    the recall step times the precision there; NaN without a positive."""
    positives = int(y.sum())
    if positives == 0:
        return float("nan")
    order = np.argsort(-s, kind="mergesort")
    s, y = s[order], y[order]
    last = np.r_[np.flatnonzero(np.diff(s)), len(s) - 1]  # each distinct score's last row
    tps = np.cumsum(y)[last]
    precision = tps / (last + 1)
    recall = tps / positives
    return float(np.sum(np.diff(np.r_[0.0, recall]) * precision))


def roc_auc(y: np.ndarray, s: np.ndarray) -> float:
    """ROC AUC (the Mann-Whitney statistic, ties counted half); NaN with one label only."""
    positives = int(y.sum())
    negatives = len(y) - positives
    if positives == 0 or negatives == 0:
        return float("nan")
    ranks = rankdata(s)
    return float((ranks[y == 1].sum() - positives * (positives + 1) / 2) / (positives * negatives))


def point(y: np.ndarray, s: np.ndarray) -> dict[str, float | None]:
    """AP and ROC AUC by scikit-learn itself; None where the pairs hold one label only."""
    from sklearn.metrics import average_precision_score, roc_auc_score

    if len(np.unique(y)) < 2:
        return {"ap": None, "roc_auc": None}
    return {
        "ap": float(average_precision_score(y, s)),
        "roc_auc": float(roc_auc_score(y, s)),
    }


@dataclass(frozen=True)
class Replicates:
    """Bootstrap replicates of every model: ``scenes[scene][metric]`` and ``pooled[metric]``
    and ``mean[metric]`` are arrays of shape (models, replicates)."""

    scenes: dict[str, dict[str, np.ndarray]]
    pooled: dict[str, np.ndarray]
    mean: dict[str, np.ndarray]


METRICS = {"ap": average_precision, "roc_auc": roc_auc}


def bootstrap(
    scene: np.ndarray, y: np.ndarray, scores: np.ndarray, resamples: int, seed: int
) -> Replicates:
    """Replicates of AP and ROC AUC per scene, pooled over the set, and their mean over
    scenes, for each row of ``scores`` (models x pairs), pairs resampled within scenes."""
    rng = np.random.default_rng(seed)
    names = sorted(set(scene.tolist()))
    rows = {name: np.flatnonzero(scene == name) for name in names}
    n_models = scores.shape[0]
    shape = (n_models, resamples)
    per_scene = {n: {m: np.full(shape, np.nan) for m in METRICS} for n in names}
    pooled = {m: np.full(shape, np.nan) for m in METRICS}
    with progress_bar("bootstrap", total=resamples, unit="resamples") as advance:
        for r in range(resamples):
            drawn = [rows[n][rng.integers(0, len(rows[n]), len(rows[n]))] for n in names]
            every = np.concatenate(drawn)
            for k in range(n_models):
                for metric, f in METRICS.items():
                    for name, idx in zip(names, drawn, strict=True):
                        per_scene[name][metric][k, r] = f(y[idx], scores[k, idx])
                    pooled[metric][k, r] = f(y[every], scores[k, every])
            advance(1)
    mean = {}
    for metric in METRICS:
        stack = np.stack([per_scene[n][metric] for n in names])  # scenes x models x reps
        with warnings.catch_warnings():  # a replicate where no scene has a figure: NaN
            warnings.simplefilter("ignore", RuntimeWarning)
            mean[metric] = np.nanmean(stack, axis=0) if len(names) else np.full(shape, np.nan)
    return Replicates(per_scene, pooled, mean)


def interval(values: np.ndarray) -> tuple[float | None, float | None]:
    """The percentile interval of replicates (None where no replicate has a figure)."""
    defined = values[np.isfinite(values)]
    if not len(defined):
        return None, None
    tail = 100 * (1 - LEVEL) / 2
    low, high = np.percentile(defined, [tail, 100 - tail])
    return float(low), float(high)
