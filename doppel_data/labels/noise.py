"""Wrong labels expected in a set of pairs, from the mislabel filter's doubts about each photo
(``doubt`` in ``suspicious.parquet``): what mine-pairs puts in its marker and split in its card.
"""

from __future__ import annotations

import numpy as np


def expected_wrong(doubt_a: np.ndarray, doubt_b: np.ndarray) -> np.ndarray:
    """Each pair's probability that its label is wrong, given both photos' doubts (NaN: not
    judged, taken as 0): one of the two misfiled, not both (two photos misfiled the same way
    keep their pair's label, in a scene of two sides)."""
    da, db = np.nan_to_num(doubt_a), np.nan_to_num(doubt_b)
    out: np.ndarray = da * (1 - db) + db * (1 - da)
    return out


def estimate(doubt_a: np.ndarray, doubt_b: np.ndarray) -> float | None:
    """The expected share of wrong labels over pairs (None: no pair)."""
    if not len(doubt_a):
        return None
    return float(expected_wrong(doubt_a, doubt_b).mean())
