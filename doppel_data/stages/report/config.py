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


@dataclass(kw_only=True)
class CompareConfig:
    """Which manifest folder to hold against the paper."""

    manifest_dir: Path = option(help="A folder written by `doppel-data split`.", argument=True)
