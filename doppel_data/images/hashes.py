"""A photo's perceptual hash: the same photo at another size or re-encoded hashes (nearly)
the same. split's leakage check and the ids export (a release that hydrates) read it."""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
from PIL import Image

BLOCK = 4096  # files handed to the threads at a time


def dhash(path: Path) -> int:
    """64-bit dHash: brightness gradients of a 9x8 grey thumbnail; ValueError when the file
    does not decode."""
    try:
        with Image.open(path) as im:
            grey = im.convert("L").resize((9, 8), Image.Resampling.LANCZOS)
    except (OSError, SyntaxError, Image.DecompressionBombError) as e:
        raise ValueError(f"does not decode: {e}") from e
    small = np.asarray(grey, np.int16)
    bits = (small[:, 1:] > small[:, :-1]).ravel()
    return int(np.packbits(bits).view(">u8")[0])


def dhash_files(
    files: list[Path], threads: int, advance: Callable[[int], None] | None = None
) -> list[int | ValueError]:
    """:func:`dhash` of each file, in order, ``threads`` at a time (Pillow decodes and
    resizes without the GIL, so threads use every core); a file that does not decode gets
    its ValueError in its place, for the caller to name."""

    def one(path: Path) -> int | ValueError:
        try:
            return dhash(path)
        except ValueError as e:
            return e

    results: list[int | ValueError] = []
    if threads <= 1 or len(files) < 2:
        for path in files:
            results.append(one(path))
            if advance:
                advance(1)
        return results
    with ThreadPoolExecutor(threads) as pool:
        for start in range(0, len(files), BLOCK):  # futures for a block, not for a million
            for value in pool.map(one, files[start : start + BLOCK]):
                results.append(value)
                if advance:
                    advance(1)
    return results
