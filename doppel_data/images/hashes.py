"""A photo's perceptual hash: the same photo at another size or re-encoded hashes (nearly)
the same. split's leakage check and the ids export (a release that hydrates) read it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image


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
