"""Settings of ``doppel-data report`` (light: the CLI reads them for its help)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from doppel_data.config import option


@dataclass(kw_only=True)
class ReportConfig:
    """What to show."""

    manifest_dir: Path = option(help="A folder written by `doppel-data split`.", argument=True)
    sheet_pairs: int = option(
        8, min=0, help="Pairs per sheet (hardest negatives, weakest positives)."
    )
    seed: int = option(0, help="Seed of the samples drawn for plots.")
    predictions: list[Path] = option(
        [],
        help="A model's scores on the test set (as evaluate takes them, repeatable): shown "
        "beside the report's baselines, with their intervals (docs/evaluate.md).",
    )
    order: Path | None = option(
        None, help="For .npy predictions: the export's pairs list they follow (as evaluate)."
    )


@dataclass(kw_only=True)
class CompareConfig:
    """Which manifest folder to hold against the paper."""

    manifest_dir: Path = option(help="A folder written by `doppel-data split`.", argument=True)
