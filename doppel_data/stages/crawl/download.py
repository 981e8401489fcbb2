"""Fetch one image, prove it decodes, and move it into place atomically."""

from __future__ import annotations

import hashlib
import logging
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

from doppel_data.errors import RemoteError
from doppel_data.images.decode import decode, for_colmap
from doppel_data.images.hashes import dhash_hex
from doppel_data.progress import progress_bar
from doppel_data.scene.files import write_bytes_atomic
from doppel_data.stages.crawl.config import CrawlConfig
from doppel_data.stages.crawl.state import CrawlState
from doppel_data.web.http import PoliteClient

log = logging.getLogger(__name__)

DECODE_TRIES = 2  # a corrupt or truncated file is fetched once more, then recorded as failed


@dataclass(frozen=True, kw_only=True)
class DownloadJob:
    sha1: str
    url: str
    check_sha1: bool
    """Originals are checked against the API's sha1; thumbnails can't be."""


def adopt(path: Path, max_pixels: int) -> dict | None:
    """A file already in place (killed before its row was committed), if it decodes."""
    try:
        data = path.read_bytes()
        width, height, _ = decode(data, max_pixels)
    except (OSError, ValueError):
        return None
    return {
        "status": "ok",
        "local_width": width,
        "local_height": height,
        "local_bytes": len(data),
        "dhash": dhash_hex(data),
    }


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
            data, width, height, ext = for_colmap(data, max_pixels)
        except ValueError as e:
            reason = str(e)
            if "pixel cap" in reason:
                break
            continue
        rel = f"images/{job.sha1}.{ext}"
        write_bytes_atomic(images_dir.parent / rel, data, fsync=False)
        return {
            "status": "ok",
            "local_path": rel,
            "local_width": width,
            "local_height": height,
            "local_bytes": len(data),
            "dhash": dhash_hex(data),
        }
    log.warning("failed %s: %s", job.url, reason)
    return {"status": "failed", "reason": reason}


def download_all(
    config: CrawlConfig,
    state: CrawlState,
    client: PoliteClient,
    jobs: dict[str, DownloadJob],
    images: Path,
) -> None:
    """Fetch what is missing, at most ``config.downloads`` at once; each result committed."""
    images.mkdir(parents=True, exist_ok=True)
    variant = "original" if config.original else f"w{config.width}"
    todo = []
    for sha1, job in sorted(jobs.items()):
        existing = sorted(images.glob(f"{sha1}.*"))
        adopted = adopt(existing[0], config.max_pixels) if existing else None
        if adopted:
            adopted["local_path"] = f"images/{existing[0].name}"
            state.save_download(sha1, variant, adopted)
        else:
            todo.append(job)
    if len(todo) < len(jobs):
        log.info("adopted %d files already on disk", len(jobs) - len(todo))
    with (
        progress_bar("downloading", total=len(todo)) as advance,
        ThreadPoolExecutor(max_workers=config.downloads) as pool,
    ):
        futures = {pool.submit(fetch, client, job, images, config.max_pixels): job for job in todo}
        for fut in as_completed(futures):
            state.save_download(futures[fut].sha1, variant, fut.result())
            advance(1)
