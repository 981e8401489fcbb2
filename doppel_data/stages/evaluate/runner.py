"""``doppel-data evaluate M --predictions P [--predictions P2 ...] --out DIR``: a model's
scores on a rebuilt set, as the paper computes them (AP, ROC AUC, per scene and over the
set), with bootstrap intervals, the paired difference of each model against the first, and
the references beside them (:mod:`doppel_data.scoring.evaluation`).

Writes ``evaluation.json`` (every figure and interval, unrounded; which manifest, by its
card's sha256, and which predictions, by theirs), ``evaluation.md`` (the table, also
printed) and PR and ROC curves (``curves/<scene>.png`` and ``curves/overall.png``).
"""

from __future__ import annotations

from pathlib import Path

from doppel_data import registry
from doppel_data.errors import UsageError
from doppel_data.publish.manifest import read_sets
from doppel_data.scene.files import write_bytes_atomic, write_json
from doppel_data.scoring import evaluation, tables
from doppel_data.stages.evaluate.config import EvaluateConfig


def run(config: EvaluateConfig, out: Path) -> registry.Made:
    """Score every prediction file; returns ``out``."""
    if not config.predictions:
        raise UsageError("give --predictions FILE (a model's scores), once or more")
    sets = read_sets(config.manifest_dir)
    if config.set not in sets:
        raise UsageError(f"{config.manifest_dir}: no {config.set} set")
    request = evaluation.Request(
        manifest=config.manifest_dir,
        set=config.set,
        pairs=sets[config.set],
        files=list(config.predictions),
        order=config.order,
        allow_missing=config.allow_missing,
        resamples=config.resamples,
        seed=config.seed,
    )
    scored = evaluation.evaluate(request)  # every check before anything is written
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "evaluation.json", scored.report)
    text = tables.markdown(scored.report)
    write_bytes_atomic(out / "evaluation.md", text.encode())
    tables.curves(scored.pairs, scored.names, scored.matrix, out / "curves")
    print(text)
    first = scored.report["overall"][scored.names[0]]["ap"]["value"]
    summary = {"models": len(config.predictions), "pairs": len(scored.pairs), "ap": first}
    return registry.Made(out, summary)
