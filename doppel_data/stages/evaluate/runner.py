"""``doppel-data evaluate M --predictions P [--predictions P2 ...] --out DIR``: a model's
scores on a rebuilt set, as the paper computes them (AP, ROC AUC, per scene and over the
set), with bootstrap intervals, the paired difference of each model against the first, and
the references beside them: the paper's per-scene AP where a scene is one of its 16, and
SIFT #matches (the manifest's ``n_inliers``) on this very set.

Writes ``evaluation.json`` (every figure and interval, unrounded; which manifest, by its
card's sha256, and which predictions, by theirs), ``evaluation.md`` (the table, also
printed) and PR and ROC curves (``curves/<scene>.png`` and ``curves/overall.png``).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from doppel_data import registry, scoring
from doppel_data.errors import UsageError
from doppel_data.labels.landmarks import landmarks_path
from doppel_data.paper import scenes as paper_scenes
from doppel_data.publish.manifest import read_sets
from doppel_data.scene.checksums import sha256_file
from doppel_data.scene.files import write_bytes_atomic, write_json
from doppel_data.stages.evaluate import predictions, tables
from doppel_data.stages.evaluate.config import EvaluateConfig

log = logging.getLogger(__name__)

SIFT = "SIFT #matches"  # the baseline computed on the set itself
PAPER_COLUMNS = {"ap_doppelgangers": "paper: classifier", "ap_sift_n": "paper: SIFT #matches"}


def run(config: EvaluateConfig, out: Path) -> registry.Made:
    """Score every prediction file; returns ``out``."""
    if not config.predictions:
        raise UsageError("give --predictions FILE (a model's scores), once or more")
    sets = read_sets(config.manifest_dir)
    if config.set not in sets:
        raise UsageError(f"{config.manifest_dir}: no {config.set} set")
    pairs = sets[config.set].reset_index(drop=True)
    models = _read_all(config, pairs)
    keep = np.all([np.isfinite(m.score) for m in models], axis=0)
    scored = pairs[keep].reset_index(drop=True)
    matrix = np.stack([m.score[keep] for m in models] + [scored["n_inliers"].to_numpy(float)])
    names = [m.name for m in models] + [SIFT]
    figures = _figures(config, scored, names, matrix)
    report = {
        "manifest": {
            "path": str(config.manifest_dir),
            "card_sha256": sha256_file(config.manifest_dir / "card.json"),
        },
        "set": config.set,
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
        "resamples": config.resamples,
        "seed": config.seed,
        "level": scoring.LEVEL,
        **figures,
        "paper": _paper(config.manifest_dir, sorted(figures["scenes"])),
        "paper_means": {"ap_doppelgangers": 95.2, "ap_sift_n": 83.4},
    }
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "evaluation.json", report)
    text = tables.markdown(report)
    write_bytes_atomic(out / "evaluation.md", text.encode())
    tables.curves(scored, names, matrix, out / "curves")
    print(text)
    first = figures["overall"][names[0]]["ap"]["value"]
    return registry.Made(out, {"models": len(models), "pairs": len(scored), "ap": first})


def _read_all(config: EvaluateConfig, pairs: pd.DataFrame) -> list[predictions.Scores]:
    names: list[str] = []
    found = []
    for path in config.predictions:
        name = path.stem
        while name in names or name == SIFT:
            name += "'"
        names.append(name)
        found.append(predictions.read(path, pairs, config.order, config.allow_missing, name))
    for m in found:
        if m.missing:
            log.warning("%s: %s pairs of the set have no prediction; scored without them",
                        m.name, f"{m.missing:,}")  # fmt: skip
    return found


def _figures(
    config: EvaluateConfig, pairs: pd.DataFrame, names: list[str], matrix: np.ndarray
) -> dict[str, Any]:
    """Per scene, pooled and the mean over scenes: each model's AP and ROC AUC with their
    intervals, and each model's paired difference from the first."""
    y = pairs["label"].to_numpy(int)
    scene = pairs["scene"].astype(str).to_numpy()
    reps = scoring.bootstrap(scene, y, matrix, config.resamples, config.seed)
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
    listed = manifest / "landmarks.csv"
    path = listed if listed.is_file() else landmarks_path(None)
    rows = pd.read_csv(path, dtype=str).fillna("")
    paper_name = dict(zip(rows["scene"], rows.get("paper_name", rows["scene"]), strict=True))
    figures = {r["paper_name"]: r for r in paper_scenes() if r["split"] == "test"}
    out = {}
    for name in names:
        row = figures.get(paper_name.get(name) or name) or figures.get(name)
        if row is not None:
            out[name] = {"paper_name": row["paper_name"], **{c: row[c] for c in PAPER_COLUMNS}}
    return out
