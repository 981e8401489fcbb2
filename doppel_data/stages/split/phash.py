"""Perceptual hashes compared (:func:`doppel_data.images.hashes.dhash` makes them): the same
photo at another size or re-encoded hashes (nearly) the same.

Commons files one photo under several categories, often as another file (resized, recompressed,
lightly cropped); sha1 misses those, a 64-bit difference hash (dHash) with a Hamming threshold
catches resizes and recompression (a heavy crop still escapes it).
"""

from __future__ import annotations

import numpy as np


def close_pairs(
    a: np.ndarray, b: np.ndarray, threshold: int, cells: int = 1 << 22
) -> list[tuple[int, int, int]]:
    """Index pairs (i in a, j in b, distance) whose hashes differ in <= threshold bits,
    compared ``cells`` at a time (4M: 32 MiB of xor, whatever the number of images)."""
    a, b = a.astype(np.uint64), b.astype(np.uint64)
    chunk = max(1, cells // max(len(b), 1))
    out: list[tuple[int, int, int]] = []
    for start in range(0, len(a), chunk):
        x = a[start : start + chunk, None] ^ b[None, :]
        dist = np.bitwise_count(x)
        i, j = np.nonzero(dist <= threshold)
        out.extend(zip((i + start).tolist(), j.tolist(), dist[i, j].tolist(), strict=True))
    return out
