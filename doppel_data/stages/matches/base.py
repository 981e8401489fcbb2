"""What every matcher offers the ``matches`` stage: a name, a fingerprint, batches matched.

``match`` takes rows of a manifest (``path_a``, ``path_b``, relative to the manifest's data
root) and gives, for each, ``{"kpt0", "kpt1", "conf"}`` in the official 1024 frame
(:mod:`.frame`), float32: the files the official classifier reads.
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

import numpy as np
import pandas as pd

from doppel_data.scene.folder import parse_manifest_path


class Matcher(Protocol):
    name: str
    batch: int  # rows per call of match

    def fingerprint(self, path_a: str) -> str:
        """What decides this row's matches (weights, frame, options; a scene's database)."""
        ...

    def match(self, rows: pd.DataFrame) -> list[dict[str, np.ndarray]]: ...


def scene_file(manifest_dir: Path, path: str) -> tuple[Path, str]:
    """The scene folder of a manifest path and the image's name inside it."""
    root, scene, local = parse_manifest_path(path)
    return manifest_dir / "data" / root / scene, local


def image_path(manifest_dir: Path, path: str) -> Path:
    scene, name = scene_file(manifest_dir, path)
    return scene / name
