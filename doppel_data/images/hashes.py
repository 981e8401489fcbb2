"""A photo's perceptual hash: the same photo at another size or re-encoded hashes (nearly)
the same. split's leakage check and the ids export (a release that hydrates) read it."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from PIL import Image


def dhash(path: Path | bytes) -> int:
    """64-bit dHash: brightness gradients of a 9x8 grey thumbnail; ValueError when the file
    (or the bytes of one) does not decode."""
    try:
        with Image.open(io.BytesIO(path) if isinstance(path, bytes) else path) as im:
            grey = im.convert("L").resize((9, 8), Image.Resampling.LANCZOS)
    except (OSError, SyntaxError, Image.DecompressionBombError) as e:
        raise ValueError(f"does not decode: {e}") from e
    small = np.asarray(grey, np.int16)
    bits = (small[:, 1:] > small[:, :-1]).ravel()
    return int(np.packbits(bits).view(">u8")[0])


def dhash_hex(path: Path | bytes) -> str | None:
    """:func:`dhash` as images.parquet and a release's ids.parquet keep it, 16 hex digits;
    None when the file does not decode (a writer that got this far has decoded it already,
    so None leaves the hash to split, which names the file)."""
    try:
        return as_hex(dhash(path))
    except ValueError:
        return None


def as_hex(value: int) -> str:
    """A dHash as files keep it: 16 lower-case hex digits."""
    return f"{value:016x}"


def dhash_or_error(path: Path) -> int | ValueError:
    """:func:`dhash`, or its ValueError as the value (a worker process hands it back)."""
    try:
        return dhash(path)
    except ValueError as e:
        return e


def dhash_chunk(files: list[str]) -> list[int | ValueError]:
    """:func:`dhash_or_error` of each file: a worker process's share (Pillow's decode and
    resize release the GIL, but opening a JPEG is Python and holds it, so threads gain
    nothing: 2 threads 5.6 s, 1 thread 5.1 s, 2 processes 2.8 s for 12,000 small JPEGs)."""
    return [dhash_or_error(Path(f)) for f in files]
