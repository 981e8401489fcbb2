"""``doppel-data import-folder``: your own photos, ``ROOT/<direction>/**/*.jpg``, as a scene.

Direction folder names go through the crawler's rules (``north``, ``Nordseite``, ``façade
sud`` ...), so WikiScenes-like trees work. Files are copied into the scene folder under their
sha1, and ``images.parquet`` gets the crawler's columns.
"""

from __future__ import annotations

import hashlib
import logging
from pathlib import Path

import pyarrow as pa
from PIL import Image

from doppel_data import schemas, stages
from doppel_data.directions import detect
from doppel_data.errors import UsageError
from doppel_data.images import decode
from doppel_data.parquet_io import write_bytes_atomic, write_table
from doppel_data.progress import progress_bar
from doppel_data.scene import Scene
from doppel_data.sources.config import ImportConfig

log = logging.getLogger(__name__)

SUFFIXES = {".jpg", ".jpeg", ".png", ".webp"}
MAX_PIXELS = 100_000_000
FORMATS = {"jpg": "JPEG", "png": "PNG", "webp": "WEBP"}


def run(config: ImportConfig, out_dir: Path) -> Path:
    """Copy and describe the photos; returns the scene folder."""
    if not config.root.is_dir():
        raise UsageError(f"{config.root} is not a folder")
    scene_dir = out_dir / config.scene
    paths = sorted(p for p in config.root.rglob("*") if p.suffix.lower() in SUFFIXES)
    rows = []
    with progress_bar("importing", total=len(paths)) as advance:
        for path in paths:
            rows.append(_import(path, config, scene_dir))
            advance(1)
    if not rows:
        raise UsageError(f"{config.root}: no jpg, png or webp files found")
    write_table(pa.Table.from_pylist(rows, schema=schemas.IMAGES), Scene(scene_dir).images)
    labelled = sum(1 for r in rows if r["direction"])
    log.info("imported %d/%d images with a direction label into %s", labelled, len(rows), scene_dir)
    stages.complete("import-folder", config, Scene(scene_dir))
    return scene_dir


def _import(path: Path, config: ImportConfig, scene_dir: Path) -> dict:
    """One file: copied under its sha1 when it decodes; its images.parquet row."""
    rel = path.relative_to(config.root)
    folder = rel.parts[0] if len(rel.parts) > 1 else ""
    found = detect(folder) if folder else None
    data = path.read_bytes()
    sha1 = hashlib.sha1(data).hexdigest()
    row = {name: None for name in schemas.IMAGES.names}
    row.update(scene=config.scene, image_id=f"folder:{rel.as_posix()}", title=rel.as_posix(),
               sha1=sha1, size_bytes=len(data), categories=[folder] if folder else [],
               direction=found.label if found else None,
               direction_rule=f"folder '{folder}': {found.rule}" if found and found.label
               else None)  # fmt: skip
    try:
        width, height, ext = decode(data, MAX_PIXELS)
    except ValueError as e:
        row.update(status="failed", reason=str(e))
        return row
    local = f"images/{sha1}.{ext}"
    if not (scene_dir / local).exists():
        write_bytes_atomic(scene_dir / local, data, fsync=False)
    row.update(status="ok", local_path=local, width=width, height=height, local_width=width,
               local_height=height, mime=Image.MIME.get(FORMATS[ext]))  # fmt: skip
    return row
