"""Image files we accept: the raster types, and a full decode that proves a file is usable.

Shared by every source of images (crawl downloads, import-folder).
"""

from __future__ import annotations

import io
import warnings

from PIL import Image

RASTER_MIMES = {"image/jpeg": "jpg", "image/png": "png", "image/webp": "webp"}
FORMAT_EXT = {"JPEG": "jpg", "PNG": "png", "WEBP": "webp", "MPO": "jpg"}
COLMAP_EXTS = {"jpg", "png"}  # what every COLMAP build reads; the rest is converted to PNG


def decode(data: bytes, max_pixels: int) -> tuple[int, int, str]:
    """Width, height and extension of a fully decoded image; ValueError when unusable."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            with Image.open(io.BytesIO(data)) as im:
                width, height = im.size
                if width * height > max_pixels:
                    raise ValueError(f"{width}x{height} is over the {max_pixels:,} pixel cap")
                fmt = im.format or ""
                im.load()
    except (OSError, SyntaxError, Image.DecompressionBombError, Warning) as e:
        raise ValueError(f"does not decode: {e}") from e
    if fmt not in FORMAT_EXT:
        raise ValueError(f"unsupported image format {fmt or 'unknown'}")
    return width, height, FORMAT_EXT[fmt]


def for_colmap(data: bytes, max_pixels: int) -> tuple[bytes, int, int, str]:
    """The bytes to store, width, height and extension: a format COLMAP may not read (WebP)
    is converted to PNG, losslessly; ValueError when the file is unusable."""
    width, height, ext = decode(data, max_pixels)
    if ext in COLMAP_EXTS:
        return data, width, height, ext
    with Image.open(io.BytesIO(data)) as im:
        rgb = im.convert("RGBA" if im.mode in ("RGBA", "LA", "P") else "RGB")
        out = io.BytesIO()
        rgb.save(out, format="PNG")
    return out.getvalue(), width, height, "png"
