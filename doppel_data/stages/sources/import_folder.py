"""``doppel-data import-folder``: your own photos, ``ROOT/<direction>/**/*.jpg``, as a scene.

Direction folder names go through the crawler's rules (``north``, ``Nordseite``, ``façade
sud`` ...), so WikiScenes-like trees work. With the landmark's ``--lat`` and ``--lon``, the
EXIF GPS position and heading of each photo label it too (doppel_data.labels.geo), so a flat folder
of phone photos needs no direction folders. Files are copied into the scene folder under their
sha1 (WebP converted to PNG, which every COLMAP build reads), and ``images.parquet`` gets the
crawler's columns. Links leading out of ROOT, special files and files over ``--max-mb`` are
refused with a reason in their row.
"""

from __future__ import annotations

import hashlib
import logging
import os
import stat
from pathlib import Path
from typing import Any

import pyarrow as pa

from doppel_data.errors import UsageError
from doppel_data.images.decode import for_colmap
from doppel_data.images.hashes import dhash_hex
from doppel_data.labels import pose_files
from doppel_data.labels.directions import detect
from doppel_data.labels.exif import camera_columns, from_image_bytes, lens_of
from doppel_data.labels.geo import distance_bearing, label_rows, log_labels
from doppel_data.labels.poses import horizontal_fov, turn
from doppel_data.progress import progress_bar
from doppel_data.scene import schemas
from doppel_data.scene.files import write_bytes_atomic, write_table
from doppel_data.scene.folder import Scene
from doppel_data.stages.sources.config import ImportConfig

log = logging.getLogger(__name__)

MIMES = {"jpg": "image/jpeg", "png": "image/png"}

SUFFIXES = {".jpg", ".jpeg", ".png", ".webp"}
MAX_PIXELS = 100_000_000


def run(config: ImportConfig, scene: Scene) -> Path:
    """Copy and describe the photos into the scene folder; returns it."""
    if not config.root.is_dir():
        raise UsageError(f"{config.root} is not a folder")
    scene_dir = scene.root
    paths = candidates(config.root)
    rows = []
    with progress_bar("importing", total=len(paths)) as advance:
        for path in paths:
            rows.append(_import(path, config, scene_dir))
            advance(1)
    if not rows:
        raise UsageError(f"{config.root}: no jpg, png or webp files found")
    if config.poses not in (None, "exif"):
        apply_pose_file(rows, pose_files.read(Path(config.poses)))
    _settle_poses(rows, config)
    log_labels(label_rows(rows, config), config)
    write_table(pa.Table.from_pylist(rows, schema=schemas.IMAGES), Scene(scene_dir).images)
    labelled = sum(1 for r in rows if r["direction"])
    failed = sum(1 for r in rows if r["status"] != "ok")
    log.info(
        "imported %d/%d images with a direction label into %s (%d refused)",
        labelled,
        len(rows),
        scene_dir,
        failed,
    )
    return scene_dir


def candidates(root: Path) -> list[Path]:
    """Image files under ``root`` by suffix, found without following folder links."""
    out = []
    for folder, dirs, files in os.walk(root, followlinks=False):
        dirs.sort()
        out += [Path(folder) / f for f in files if Path(f).suffix.lower() in SUFFIXES]
    return sorted(out)


def read_bounded(path: Path, root: Path, max_bytes: int) -> bytes:
    """The bytes of a regular file under ``root``; ValueError (the reason) for anything else:
    a link out of ``root`` or to nothing, a FIFO or device, a file over ``max_bytes``."""
    if path.is_symlink():
        if not path.exists():
            raise ValueError("dangling symbolic link")
        target, base = path.resolve(), root.resolve()
        if base not in target.parents:
            raise ValueError(f"symbolic link to {target}, outside the import root")
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)  # a FIFO must not block the import
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise ValueError("not a regular file (a FIFO, socket or device)")
        if info.st_size > max_bytes:
            raise ValueError(f"{info.st_size:,} bytes is over the {max_bytes:,} byte cap")
        with os.fdopen(fd, "rb", closefd=False) as f:
            data = f.read(max_bytes + 1)
    finally:
        os.close(fd)
    if len(data) > max_bytes:
        raise ValueError(f"more than the {max_bytes:,} byte cap")
    return data


def _import(path: Path, config: ImportConfig, scene_dir: Path) -> dict:
    """One file: copied under its sha1 when it decodes; its images.parquet row."""
    rel = path.relative_to(config.root)
    folder = rel.parts[0] if len(rel.parts) > 1 else ""
    found = detect(folder) if folder else None
    row: dict[str, Any] = {name: None for name in schemas.IMAGES.names}
    row.update(license=config.license, artist=config.author)
    row.update(
        scene=scene_dir.name,
        image_id=f"folder:{rel.as_posix()}",
        title=rel.as_posix(),
        categories=[folder] if folder else [],
        direction=found.label if found else None,
        direction_rule=f"folder '{folder}': {found.rule}" if found and found.label else None,
    )
    try:
        data = read_bounded(path, config.root, config.max_mb * 1_000_000)
        row.update(sha1=hashlib.sha1(data).hexdigest(), size_bytes=len(data))
        row.update(camera_columns(from_image_bytes(data)))
        stored, width, height, ext = for_colmap(data, MAX_PIXELS)
        lens = lens_of(data)
        row["camera_fov"] = horizontal_fov(
            width, height, lens.focal_35mm, lens.focal_mm, lens.sensor_width_mm
        )
    except (OSError, ValueError) as e:
        row.update(status="failed", reason=str(e))
        log.warning("refused %s: %s", rel, e)
        return row
    local = f"images/{row['sha1']}.{ext}"
    if not (scene_dir / local).exists():
        write_bytes_atomic(scene_dir / local, stored, fsync=False)
    row.update(
        status="ok",
        local_path=local,
        width=width,
        height=height,
        local_width=width,
        local_height=height,
        mime=MIMES[ext],
        local_bytes=len(stored),
        dhash=dhash_hex(stored),
    )
    return row


DISAGREE_METRES, DISAGREE_DEGREES = 10.0, 10.0  # a file and EXIF disagree beyond these


def apply_pose_file(rows: list[dict[str, Any]], poses: pose_files.PoseFile) -> None:
    """Each photo's pose from the file where it has one: the file wins over EXIF (it is what
    the user chose to give); where both place a camera, disagreements are counted."""
    matched = disagree = 0
    for row in rows:
        pose = poses.find(row["title"])
        if pose is None:
            continue
        matched += 1
        if pose.placed and row["camera_lat"] is not None and _disagree(row, pose):
            disagree += 1
        row.update(
            camera_lat=pose.lat,
            camera_lon=pose.lon,
            camera_heading=pose.heading,
            camera_altitude=pose.altitude,
            captured_at=pose.captured_at,
            sequence=pose.sequence,
            geo_source=pose.source,
            geo_reason=None if pose.placed else f"{pose.source}: no position or heading",
        )
        if pose.fov is not None:
            row["camera_fov"] = pose.fov
    log.info(
        "poses: %d/%d photos in %s (the file wins over EXIF); %d disagree with their EXIF "
        "by more than %g m or %g degrees",
        matched,
        len(rows),
        poses.path.name,
        disagree,
        DISAGREE_METRES,
        DISAGREE_DEGREES,
    )


def _disagree(row: dict[str, Any], pose: pose_files.Pose) -> bool:
    assert pose.lat is not None and pose.lon is not None  # pose.placed
    metres, _ = distance_bearing(row["camera_lat"], row["camera_lon"], pose.lat, pose.lon)
    if metres > DISAGREE_METRES:
        return True
    if row["camera_heading"] is None or pose.heading is None:
        return False
    return float(turn(row["camera_heading"], pose.heading)) > DISAGREE_DEGREES


def _settle_poses(rows: list[dict[str, Any]], config: ImportConfig) -> None:
    """The default field of view where nothing gave one; how many photos have no pose, in
    the log."""
    for row in rows:
        if row["camera_fov"] is None:
            row["camera_fov"] = config.fov
    ok = [r for r in rows if r["status"] == "ok"]
    placed = sum(1 for r in ok if r["camera_lat"] is not None and r["camera_heading"] is not None)
    if config.poses is not None or placed:
        log.info(
            "%d/%d photos have a position and heading; %d kept without (no geometry pair label)",
            placed,
            len(ok),
            len(ok) - placed,
        )
