"""Settings of ``doppel-data evaluate`` (light: the CLI reads them for its help)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from doppel_data.config import option


@dataclass(kw_only=True)
class EvaluateConfig:
    """Which predictions to score, on which set, and how the intervals are drawn."""

    manifest_dir: Path = option(help="A folder written by `doppel-data split`.", argument=True)
    predictions: list[Path] = option(
        [],
        help="A model's scores (higher: the same surface), repeatable: CSV or parquet of "
        "pair_id,score or image_a,image_b,score, or a .npy in the order of --order. The "
        "first is the one the others are compared with.",
    )
    order: Path | None = option(
        None,
        help="For .npy predictions: the pairs list they follow, an export's "
        "pairs_metadata/test_pairs.npy (export --format doppelgangers), in the order the "
        "official test.py reads it.",
    )
    set: str = option(
        "test",
        choices=("test", "train", "train_flip", "train_megadepth"),
        help="The manifest set to score.",
    )
    allow_missing: bool = option(
        False, help="Score the pairs that have a prediction; say how many had none."
    )
    resamples: int = option(1000, min=100, help="Bootstrap replicates of every interval.")
    seed: int = option(0, help="Seed of the bootstrap.")
