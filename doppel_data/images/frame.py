"""The image frame the official classifier reads matches in.

Each image is resized so that its longer edge is 1024 pixels, both sides are rounded down to
a multiple of 8, and the result is zero-padded into a 1024x1024 square (padding at the right
and bottom, with a mask at 1/8 resolution saying which coarse cells hold image). Match
coordinates are pixels of that resized (unpadded) image.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

LONG_EDGE = 1024
DIVISOR = 8


def frame_size(width: int, height: int) -> tuple[int, int]:
    """Width and height of an image in the frame."""
    scale = LONG_EDGE / max(width, height)
    w, h = round(width * scale), round(height * scale)
    return max(DIVISOR, w // DIVISOR * DIVISOR), max(DIVISOR, h // DIVISOR * DIVISOR)


def to_frame(points: np.ndarray, width: int, height: int) -> np.ndarray:
    """Pixel coordinates of the original image, in the frame (x and y scaled apart)."""
    w, h = frame_size(width, height)
    scaled: np.ndarray = points * np.array([w / width, h / height], np.float32)
    return scaled.astype(np.float32)


def prepare(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """The padded grayscale image in [0, 1] (1 x S x S, float32) and its mask (S x S, bool,
    True on image pixels; kornia samples it at the coarse cells, as the official script's
    1/8 mask), as the matcher is fed."""
    from PIL import Image

    with Image.open(path) as im:
        grey = im.convert("L")
        w, h = frame_size(*grey.size)
        small = np.asarray(grey.resize((w, h), Image.Resampling.BILINEAR), np.float32) / 255
    side = max(w, h)
    image = np.zeros((1, side, side), np.float32)
    image[0, :h, :w] = small
    mask = np.zeros((side, side), bool)
    mask[:h, :w] = True
    return image, mask
