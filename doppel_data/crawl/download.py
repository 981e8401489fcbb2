"""Fetch one image, prove it decodes, and move it into place atomically."""

from __future__ import annotations

import hashlib
import io
import logging
import warnings
from dataclasses import dataclass
from pathlib import Path

from PIL import Image

from doppel_data.errors import RemoteError
from doppel_data.http import PoliteClient
from doppel_data.parquet_io import write_bytes_atomic

log = logging.getLogger(__name__)

RASTER_MIMES = {"image/jpeg": "jpg", "image/png": "png", "image/webp": "webp"}
FORMAT_EXT = {"JPEG": "jpg", "PNG": "png", "WEBP": "webp", "MPO": "jpg"}
DECODE_TRIES = 2  # a corrupt or truncated file is fetched once more, then recorded as failed


@dataclass(frozen=True, kw_only=True)
class DownloadJob:
    sha1: str
    url: str
    check_sha1: bool
    """Originals are checked against the API's sha1; thumbnails can't be."""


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


def adopt(path: Path, max_pixels: int) -> dict | None:
    """A file already in place (killed before its row was committed), if it decodes."""
    try:
        width, height, _ = decode(path.read_bytes(), max_pixels)
    except (OSError, ValueError):
        return None
    return {"status": "ok", "local_width": width, "local_height": height}


def fetch(client: PoliteClient, job: DownloadJob, images_dir: Path, max_pixels: int) -> dict:
    """Download with one retry on a bad file; a row fragment with status and reason."""
    reason = "not tried"
    for _ in range(DECODE_TRIES):
        try:
            with client.download_permit(job.url):
                resp = client.get(job.url)
        except RemoteError as e:
            return {"status": "failed", "reason": str(e)}
        if resp.status_code != 200:
            return {"status": "failed", "reason": f"HTTP {resp.status_code} for {job.url}"}
        data = resp.content
        if job.check_sha1 and hashlib.sha1(data).hexdigest() != job.sha1:
            reason = "sha1 differs from the API's"
            continue
        try:
            width, height, ext = decode(data, max_pixels)
        except ValueError as e:
            reason = str(e)
            if "pixel cap" in reason:
                break
            continue
        rel = f"images/{job.sha1}.{ext}"
        write_bytes_atomic(images_dir.parent / rel, data, fsync=False)
        return {"status": "ok", "local_path": rel, "local_width": width, "local_height": height}
    log.warning("failed %s: %s", job.url, reason)
    return {"status": "failed", "reason": reason}
