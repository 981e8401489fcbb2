"""Perceptual hashes compared (:func:`doppel_data.images.hashes.dhash` makes them): the same
photo at another size or re-encoded hashes (nearly) the same.

Commons files one photo under several categories, often as another file (resized, recompressed,
lightly cropped); sha1 misses those, a 64-bit difference hash (dHash) with a Hamming threshold
catches resizes and recompression (a heavy crop still escapes it).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np


def close_pairs(
    a: np.ndarray, b: np.ndarray, threshold: int, cells: int = 1 << 22, threads: int = 2
) -> list[tuple[int, int, int]]:
    """Index pairs (i in a, j in b, distance) whose hashes differ in <= threshold bits,
    compared ``cells`` at a time (4M: 32 MiB of xor a thread, whatever the number of
    images), blocks in ``threads`` threads (numpy's kernels release the GIL)."""
    a, b = a.astype(np.uint64), b.astype(np.uint64)
    chunk = max(1, cells // max(len(b), 1))

    def block(start: int) -> list[tuple[int, int, int]]:
        dist = np.bitwise_count(a[start : start + chunk, None] ^ b[None, :])
        close = dist <= threshold
        if not close.any():  # the usual case: cheaper than nonzero
            return []
        i, j = np.nonzero(close)
        return list(zip((i + start).tolist(), j.tolist(), dist[i, j].tolist(), strict=True))

    starts = range(0, len(a), chunk)
    if threads <= 1 or len(starts) < 2:
        return [hit for start in starts for hit in block(start)]
    with ThreadPoolExecutor(threads) as pool:
        return [hit for hits in pool.map(block, starts) for hit in hits]
