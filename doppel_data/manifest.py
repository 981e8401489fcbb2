"""Reading manifests from training code: ``doppel_data.read_manifest(folder, set)``."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

SETS = ("train", "train_flip", "train_megadepth", "test")


def read_manifest(manifest_dir: str | Path, set: str) -> pd.DataFrame:
    """One set of a manifest folder, with ``abs_path_a`` and ``abs_path_b`` added."""
    if set not in SETS:
        raise ValueError(f"set must be one of {SETS}, not {set!r}")
    folder = Path(manifest_dir)
    df = pd.read_parquet(folder / f"{set}.parquet")
    root = (folder / "data").resolve()
    for side in ("a", "b"):
        df[f"abs_path_{side}"] = [str(root / p) for p in df[f"path_{side}"]]
    return df
