"""``doppel-data compare-paper``: one line per figure further from the paper's than allowed.

The same comparison as the report's side-by-side tables (:func:`.paper.compare`),
for a rebuild to be checked with one command. It exits 0 whatever it finds: the lines are the
finding (docs/landmarks.md says what each tolerance is and why).
"""

from __future__ import annotations

import logging

import typer

from doppel_data.paper import paper_names
from doppel_data.publish.manifest import TEST
from doppel_data.stages.report import match_metrics, paper
from doppel_data.stages.report.config import CompareConfig
from doppel_data.stages.report.metrics import summarize
from doppel_data.stages.report.runner import load

log = logging.getLogger(__name__)


def run(config: CompareConfig) -> None:
    """Print the differences; nothing is written."""
    sets = {k: v for k, v in load(config.manifest_dir).items() if len(v)}
    report = summarize(sets) if sets else {"sets": {}, "totals": _empty()}
    names = paper_names(config.manifest_dir)
    if TEST in sets:
        report["matchers"] = match_metrics.baselines(config.manifest_dir, sets[TEST], names)
    found = paper.compare(report, names)["differences"]
    for line in found:
        typer.echo(line)
    log.info(
        "%d figures differ from the paper's beyond the tolerances %s", len(found), paper.TOLERANCES
    )


def _empty() -> dict:
    return {"images": 0, "pairs": 0, "negatives": 0, "positives": 0}
