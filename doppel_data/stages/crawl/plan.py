"""Planning a crawl: one typed row per listed file page, and the downloads still to do.

Each photo is downloaded once per sha1: a page whose bytes equal an earlier page's is
``skipped`` ("same file as ...") and points at the same local file.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from doppel_data.images.decode import RASTER_MIMES
from doppel_data.labels.exif import camera_columns, from_mediawiki
from doppel_data.labels.geo import label_rows, log_labels
from doppel_data.labels.location import camera_location
from doppel_data.scene import schemas
from doppel_data.stages.crawl.config import CrawlConfig
from doppel_data.stages.crawl.download import DownloadJob
from doppel_data.stages.crawl.labels import image_labels, imageinfo
from doppel_data.stages.crawl.state import CrawlState
from doppel_data.web.api import page_text
from doppel_data.web.names import plain_text


@dataclass(kw_only=True)
class FileRow:
    """A file page as ``images.parquet`` records it, plus how it gets its file."""

    scene: str
    image_id: str
    page_id: int
    title: str
    sha1: str | None
    mime: str | None
    width: int | None
    height: int | None
    size_bytes: int | None
    url: str | None
    thumb_url: str | None
    description_url: str | None
    categories: list[str]
    direction: str | None
    direction_rule: str | None
    license: str | None
    license_url: str | None
    artist: str | None
    local_path: str | None = None
    local_width: int | None = None
    local_height: int | None = None
    status: str = "skipped"
    reason: str | None = None
    camera_lat: float | None = None
    camera_lon: float | None = None
    camera_heading: float | None = None
    geo_source: str | None = None
    geo_direction: str | None = None
    geo_reason: str | None = None
    label_source: str | None = None
    timestamp: str | None = None
    camera_fov: float | None = None
    camera_altitude: float | None = None
    captured_at: float | None = None
    sequence: str | None = None
    local_bytes: int | None = None
    dhash: str | None = None
    file_sha1: str | None = field(default=None, repr=False)
    """The sha1 whose download fills this row (its own, or the first page with its bytes)."""

    def record(self) -> dict[str, Any]:
        data = dataclasses.asdict(self)
        return {k: data[k] for k in schemas.IMAGES.names}


def _row(
    config: CrawlConfig,
    scene: str,
    pid: int,
    info: dict,
    categories: list[str],
    label: tuple[str | None, str | None],
) -> FileRow:
    ii = imageinfo(info)
    meta = ii.get("extmetadata") or {}
    return FileRow(
        scene=scene,
        image_id=f"commons:{pid}",
        page_id=pid,
        title=info["title"],
        sha1=ii.get("sha1"),
        mime=ii.get("mime"),
        width=ii.get("width"),
        height=ii.get("height"),
        size_bytes=ii.get("size"),
        url=ii.get("url"),
        thumb_url=ii.get("thumburl") if not config.original else None,
        description_url=ii.get("descriptionurl"),
        categories=categories,
        direction=label[0],
        direction_rule=label[1],
        license=plain_text(meta.get("LicenseShortName")),
        license_url=plain_text(meta.get("LicenseUrl")),
        artist=plain_text(meta.get("Artist")),
        timestamp=ii.get("timestamp"),
        **(_camera(info) if config.landmark() else {}),
    )


def _camera(info: dict[str, Any]) -> dict[str, Any]:
    """Where the camera stood: the file's EXIF (as the wiki read it), else the file page's
    {{Location}} template."""
    found = from_mediawiki(imageinfo(info).get("commonmetadata"))
    if found.lat is not None:
        return camera_columns(found)
    template = camera_location(page_text(info))
    if template is None:
        return camera_columns(found)  # its reason: no position, or malformed EXIF
    lat, lon, heading = template
    return {
        "camera_lat": lat,
        "camera_lon": lon,
        "camera_heading": heading,
        "geo_source": "location-template",
        "geo_reason": None,
    }


def skip_reason(config: CrawlConfig, row: FileRow) -> str | None:
    """Why a file page gets no download, or None."""
    if not row.url or not row.sha1:
        return "no file on the server (description page only)"
    if row.mime not in RASTER_MIMES:
        return f"not a raster photo ({row.mime})"
    if row.direction is None and not config.all_images and row.label_source != "conflict":
        return row.direction_rule or "no direction label"  # a conflict comes, for review
    if config.original and (row.width or 0) * (row.height or 0) > config.max_pixels:
        return f"{row.width}x{row.height} is over the {config.max_pixels:,} pixel cap"
    return None


def plan(
    config: CrawlConfig, scene: str, state: CrawlState
) -> tuple[list[FileRow], dict[str, DownloadJob]]:
    """One row per file page, and the downloads still to do (one per sha1)."""
    files, members = state.files(), state.members()
    cats = {c["page_id"]: c for c in state.categories()}
    labels = image_labels(files, members, cats)
    variant = "original" if config.original else f"w{config.width}"
    done = state.downloads()
    rows: list[FileRow] = []
    jobs: dict[str, DownloadJob] = {}
    first_of_sha1: dict[str, int] = {}
    for pid in sorted(files):
        titles = sorted(cats[c]["title"] for c in members.get(pid, []))
        rows.append(_row(config, scene, pid, files[pid], titles, labels[pid]))
    # geometry next to the categories (a row's __dict__ is the row: label_rows fills it)
    log_labels(label_rows([vars(r) for r in rows], config), config)
    for row in rows:
        pid = row.page_id
        row.reason = skip_reason(config, row)
        if row.reason is not None or row.sha1 is None:
            continue
        if row.sha1 in first_of_sha1:
            row.reason = f"same file as commons:{first_of_sha1[row.sha1]}"
            row.file_sha1 = row.sha1
        elif config.max_images is not None and len(first_of_sha1) >= config.max_images:
            row.reason = f"over --max-images {config.max_images}"
        else:
            first_of_sha1[row.sha1] = pid
            row.file_sha1 = row.sha1
            prev = done.get(row.sha1)
            retry = prev is not None and prev["status"] == "failed" and config.retry_failed
            if prev is None or prev["variant"] != variant or retry:
                url = row.url if config.original else row.thumb_url or row.url
                assert url is not None  # imageinfo gives every file with a sha1 its url
                jobs[row.sha1] = DownloadJob(sha1=row.sha1, url=url, check_sha1=config.original)
    return rows, jobs


def finish_rows(rows: list[FileRow], done: dict[str, dict]) -> list[FileRow]:
    """Fill download results into the rows; duplicates point at the file downloaded once."""
    for row in rows:
        result = done.get(row.file_sha1) if row.file_sha1 else None
        if result is None:
            continue
        row.local_path = result["local_path"]
        row.local_width, row.local_height = result["local_width"], result["local_height"]
        row.local_bytes, row.dhash = result.get("local_bytes"), result.get("dhash")
        if row.reason is None:
            row.status, row.reason = result["status"], result["reason"]
    return rows
