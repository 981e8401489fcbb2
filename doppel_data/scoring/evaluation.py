"""A model's predictions scored on a manifest's set: what ``evaluate`` writes and ``report
--predictions`` shows. Every figure with its bootstrap interval (:mod:`.metrics`), each
model's paired difference from the first, and the references: SIFT #matches and any
matcher's #matches on this very set, the paper's per-scene AP where a scene is one of its 16.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from doppel_data.paper import MEANS, paper_names
from doppel_data.paper import scenes as paper_scenes
from doppel_data.publish.match_counts import counts, match_index
from doppel_data.publish.matcher_names import MATCHERS
from doppel_data.scene.checksums import sha256_file
from doppel_data.scoring import metrics as scoring
from doppel_data.scoring import predictions

log = logging.getLogger(__name__)

SIFT = "SIFT #matches"  # the baseline computed on the set itself
PAPER_COLUMNS = ("ap_doppelgangers", "ap_sift_n")  # the classifier's AP and SIFT #matches


@dataclass(frozen=True)
class Request:
    """What to score: the manifest and its set's pairs, the prediction files, and how."""

    manifest: Path
    set: str
    pairs: pd.DataFrame
    files: list[Path]
    order: Path | None = None
    allow_missing: bool = False
    resamples: int = 1000
    seed: int = 0


@dataclass(frozen=True)
class Scored:
    """The figures (``report``, JSON-ready) and what made them (for the curves)."""

    report: dict[str, Any]
    pairs: pd.DataFrame
    names: list[str]
    matrix: np.ndarray


def evaluate(request: Request) -> Scored:
    """Every prediction file read and checked, then scored with the baselines."""
    pairs = request.pairs.reset_index(drop=True)
    models = _read_all(request, pairs)
    keep = np.all([np.isfinite(m.score) for m in models], axis=0)
    scored = pairs[keep].reset_index(drop=True)
    baselines = {SIFT: scored["n_inliers"].to_numpy(float), **_match_baselines(request, scored)}
    matrix = np.stack([m.score[keep] for m in models] + list(baselines.values()))
    names = [m.name for m in models] + list(baselines)
    figures = _figures(request, scored, names, matrix)
    report = {
        "manifest": {
            "path": str(request.manifest),
            "card_sha256": sha256_file(request.manifest / "card.json"),
        },
        "set": request.set,
        "pairs": len(pairs),
        "pairs_scored": len(scored),
        "predictions": [
            {
                "name": m.name,
                "path": str(m.path),
                "sha256": sha256_file(m.path),
                "missing": m.missing,
            }
            for m in models
        ],
        "resamples": request.resamples,
        "seed": request.seed,
        "level": scoring.LEVEL,
        **figures,
        "paper": _paper(request.manifest, sorted(figures["scenes"])),
        "paper_means": {
            "ap_doppelgangers": MEANS["doppelgangers"]["ap"],
            "ap_sift_n": MEANS["sift_matches"]["ap"],
        },
    }
    return Scored(report, scored, names, matrix)


def _read_all(request: Request, pairs: pd.DataFrame) -> list[predictions.Scores]:
    names: list[str] = []
    found = []
    for path in request.files:
        name = path.stem
        while name in names or name == SIFT or name.endswith(" #matches"):
            name += "'"
        names.append(name)
        found.append(predictions.read(path, pairs, request.order, request.allow_missing, name))
    for m in found:
        if m.missing:
            log.warning("%s: %s pairs of the set have no prediction; scored without them",
                        m.name, f"{m.missing:,}")  # fmt: skip
    return found


def _match_baselines(request: Request, pairs: pd.DataFrame) -> dict[str, np.ndarray]:
    """#matches of every matcher whose match files (``doppel-data matches``) cover the
    scored pairs, computed as the paper computes them (doppel_data.publish.match_counts)."""
    found = {}
    for matcher in MATCHERS:
        files = match_index(request.manifest, matcher, pairs)
        if files is not None:
            found[f"{matcher} #matches"] = counts(pairs, files, matcher)["n_matches"].to_numpy(
                float
            )
    return found


def _figures(
    request: Request, pairs: pd.DataFrame, names: list[str], matrix: np.ndarray
) -> dict[str, Any]:
    """Per scene, pooled and the mean over scenes: each model's AP and ROC AUC with their
    intervals, and each model's paired difference from the first."""
    y = pairs["label"].to_numpy(int)
    scene = pairs["scene"].astype(str).to_numpy()
    reps = scoring.bootstrap(scene, y, matrix, request.resamples, request.seed)
    per_scene: dict[str, Any] = {}
    for name in sorted(set(scene.tolist())):
        rows = scene == name
        found: dict[str, Any] = {
            "pairs": int(rows.sum()),
            "positives": int(y[rows].sum()),
            "negatives": int((1 - y[rows]).sum()),
            "models": {},
        }
        for k, model in enumerate(names):
            value = scoring.point(y[rows], matrix[k, rows])
            found["models"][model] = _with_intervals(value, reps.scenes[name], k)
        if found["positives"] == 0 or found["negatives"] == 0:
            found["note"] = "one label only: no AP or ROC AUC"
        found["differences"] = _differences(found["models"], reps.scenes[name], names)
        per_scene[name] = found
    overall = {}
    mean = {}
    for k, model in enumerate(names):
        overall[model] = _with_intervals(scoring.point(y, matrix[k]), reps.pooled, k)
        means = {
            m: _mean([per_scene[s]["models"][model][m]["value"] for s in per_scene])
            for m in scoring.METRICS
        }
        mean[model] = _with_intervals(means, reps.mean, k)
    return {
        "scenes": per_scene,
        "overall": overall,
        "mean_over_scenes": mean,
        "differences": {
            "overall": _differences(overall, reps.pooled, names),
            "mean_over_scenes": _differences(mean, reps.mean, names),
        },
    }


def _mean(values: list[float | None]) -> float | None:
    defined = [v for v in values if v is not None]
    return float(np.mean(defined)) if defined else None


def _with_intervals(
    value: dict[str, float | None], reps: dict[str, np.ndarray], k: int
) -> dict[str, dict[str, float | None]]:
    out = {}
    for metric in scoring.METRICS:
        low, high = scoring.interval(reps[metric][k]) if value[metric] is not None else (None, None)
        out[metric] = {"value": value[metric], "low": low, "high": high}
    return out


def _differences(
    figures: dict[str, Any], reps: dict[str, np.ndarray], names: list[str]
) -> dict[str, Any]:
    """Each other model (the baseline included) minus the first, replicate by replicate:
    the difference, its interval, and whether the interval excludes 0."""
    out: dict[str, Any] = {}
    for k, model in enumerate(names[1:], start=1):
        entry: dict[str, Any] = {"against": names[0]}
        for metric in scoring.METRICS:
            a, b = figures[names[0]][metric]["value"], figures[model][metric]["value"]
            if a is None or b is None:
                entry[metric] = {"value": None, "low": None, "high": None, "excludes_zero": False}
                continue
            low, high = scoring.interval(reps[metric][k] - reps[metric][0])
            excludes = low is not None and high is not None and (low > 0 or high < 0)
            entry[metric] = {"value": b - a, "low": low, "high": high, "excludes_zero": excludes}
        out[model] = entry
    return out


def _paper(manifest: Path, names: list[str]) -> dict[str, Any]:
    """The paper's per-scene AP (points) for the set's scenes that are among its 16: found
    through the manifest's landmark list (else the packaged one) by ``paper_name``, or by the
    scene's own name."""
    paper_name = paper_names(manifest)
    figures = {r["paper_name"]: r for r in paper_scenes() if r["split"] == "test"}
    out = {}
    for name in names:
        row = figures.get(paper_name.get(name, name))
        if row is not None:
            out[name] = {"paper_name": row["paper_name"], **{c: row[c] for c in PAPER_COLUMNS}}
    return out
