"""Pictures shared by the report's sheets and the review page: thumbnails, and two images
side by side with their verified matches drawn."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

MAX_LINES = 150


def thumbnail(path: Path, height: int) -> tuple[Image.Image, float]:
    """A resized copy and its scale, or a grey placeholder when the file is gone (a moved
    dataset)."""
    if not path.is_file():
        tile = Image.new("RGB", (height * 4 // 3, height), (200, 200, 200))
        ImageDraw.Draw(tile).text((6, height // 2), "image file missing", fill="black")
        return tile, 0.0
    with Image.open(path) as opened:
        im = opened.convert("RGB")
        scale = height / im.height
        return im.resize((max(1, round(im.width * scale)), height)), scale


def matches_tile(
    path_a: Path, path_b: Path, points: tuple[np.ndarray, np.ndarray] | None, height: int
) -> Image.Image:
    """Both images at ``height``, a line between the two ends of each verified match (at most
    ``MAX_LINES`` of them)."""
    left, sa = thumbnail(path_a, height)
    right, sb = thumbnail(path_b, height)
    tile = Image.new("RGB", (left.width + right.width, height), "white")
    tile.paste(left, (0, 0))
    tile.paste(right, (left.width, 0))
    if points is not None:
        draw = ImageDraw.Draw(tile)
        pa_, pb_ = points
        step = max(1, len(pa_) // MAX_LINES)
        for (xa, ya), (xb, yb) in zip(pa_[::step], pb_[::step], strict=True):
            draw.line([(xa * sa, ya * sa), (left.width + xb * sb, yb * sb)], fill=(0, 200, 0))
    return tile
