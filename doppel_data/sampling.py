"""Seeded samples that do not depend on the order scenes are processed in."""

from __future__ import annotations

import zlib

import numpy as np
import pandas as pd

PAIR_KEY = ["image_a", "image_b"]


def scene_rng(seed: int, scene: str) -> np.random.Generator:
    """A generator per scene, so a scene's sample does not depend on the other scenes."""
    return np.random.default_rng([seed, zlib.crc32(scene.encode())])


def sample(
    df: pd.DataFrame, n: int, rng: np.random.Generator, by: list[str] = PAIR_KEY
) -> pd.DataFrame:
    """At most ``n`` rows, drawn after sorting by ``by`` (same inputs, same rows), in order."""
    df = df.sort_values(by).reset_index(drop=True)
    if n >= len(df):
        return df
    return df.iloc[np.sort(rng.choice(len(df), n, replace=False))].reset_index(drop=True)
