"""Seeded samples that do not depend on the order scenes are processed in."""

from __future__ import annotations

import zlib
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import pandas as pd
    import pyarrow as pa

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
    return df.iloc[_draw(len(df), n, rng)].reset_index(drop=True)


def _draw(size: int, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` of ``size`` sorted rows, in order: both samples draw alike."""
    return np.sort(rng.choice(size, n, replace=False))


def sample_table(
    table: pa.Table, n: int, rng: np.random.Generator, *, presorted: bool = False
) -> pa.Table:
    """:func:`sample` of an arrow table: the same rows for the same input and generator
    (split's hundreds of scenes, without a pandas frame each). ``presorted``: the table is
    in :data:`PAIR_KEY` order already."""
    import pyarrow as pa
    import pyarrow.compute as pc

    if presorted:
        order = pa.array(np.arange(len(table)))
    else:
        order = pc.sort_indices(table, sort_keys=[(c, "ascending") for c in PAIR_KEY])
    if n < len(table):
        order = order.take(_draw(len(table), n, rng))
    elif presorted:
        return table
    return table.take(order)
