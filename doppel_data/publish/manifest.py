"""Reading manifests from training code: ``doppel_data.read_manifest(folder, set)``."""

from __future__ import annotations

import os
from pathlib import Path

import pandas as pd

from doppel_data.errors import UsageError
from doppel_data.scene.files import read_checked
from doppel_data.scene.folder import parse_manifest_path
from doppel_data.scene.schemas import MANIFEST

SETS = ("train", "train_flip", "train_megadepth", "test")


def read_manifest(
    manifest_dir: str | Path, set: str, columns: list[str] | None = None
) -> pd.DataFrame:
    """One set of a manifest folder, with ``abs_path_a`` and ``abs_path_b`` added; with
    ``columns``, those columns only (no absolute paths): a report of millions of pairs reads
    what it shows."""
    if set not in SETS:
        raise UsageError(f"set must be one of {SETS}, not {set!r}")
    folder = Path(manifest_dir)
    df = read_checked(
        folder / f"{set}.parquet", MANIFEST, hint=f"run doppel-data split {folder}", columns=columns
    )
    for side in ("a", "b"):
        if f"path_{side}" in df:
            for path in df[f"path_{side}"].unique():
                parse_manifest_path(path)  # refuses a path that leaves the dataset root
    if columns is None:
        root = str((folder / "data").resolve())
        for side in ("a", "b"):  # checked above: relative, no "..", no empty part
            df[f"abs_path_{side}"] = root + "/" + df[f"path_{side}"].astype(str)
    return df


def require_images(manifest_dir: str | Path, sets: dict[str, pd.DataFrame]) -> None:
    """Refuse (one line, exit 2) a manifest one of whose images is gone from disk, naming the
    file and its scene: checked before a stage that reads images starts its work."""
    root = Path(manifest_dir) / "data"
    for name, df in sets.items():
        for side in ("a", "b"):
            for path in df[f"path_{side}"].unique():
                if not os.path.isfile(root / path):
                    _, scene, _ = parse_manifest_path(path)
                    raise UsageError(
                        f"{root / path}: missing, an image of scene {scene} in the {name} "
                        "set; crawl or mine the scene again, then split"
                    )
