"""``doppel-data export``: a manifest folder in a layout that others read, ready to share.

Every format (:mod:`.official`, :mod:`.hf`) also writes ``credits.csv`` and ``CREDITS.md``
(:mod:`.credits`), ``manifest/<set>.parquet`` (the manifest's rows with ``file_a``/``file_b``,
where each image went), ``croissant.json`` over those, and ``SHA256SUMS`` over every file.
The export is written in a temporary folder beside ``OUT`` and renamed into place once
complete, its marker last: a failed export leaves nothing that looks finished, and ``OUT``
only ever holds one format.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import pandas as pd
import pyarrow as pa

from doppel_data import registry
from doppel_data.config import fingerprint
from doppel_data.errors import UsageError
from doppel_data.publish import croissant
from doppel_data.publish.manifest import SETS, read_sets, require_images
from doppel_data.scene import checksums, markers, schemas
from doppel_data.scene.files import write_table
from doppel_data.scene.folder import MARKERS
from doppel_data.stages.export import credits, hf, hloc_files, ids, official
from doppel_data.stages.export.common import Exported
from doppel_data.stages.export.config import ExportConfig
from doppel_data.version import __version__

log = logging.getLogger(__name__)
WRITERS = {
    "doppelgangers": official.write,
    "doppelgangers-plusplus": official.write,
    "hf": hf.write,
    "ids": ids.write,
    "hloc": hloc_files.write,
}
MANIFEST = "manifest"
IMAGE_FOLDERS = {**official.IMAGES, "hloc": hloc_files.IMAGES}  # where a format's photos are
MANIFEST_SCHEMA = pa.schema([*schemas.MANIFEST, ("file_a", pa.string()), ("file_b", pa.string())])


def _settings(config: ExportConfig) -> str:
    return fingerprint(config, keys=("format", "copy", "matches", "shard_mb"))


def _inputs(config: ExportConfig) -> dict[str, Path]:
    return {s: config.manifest_dir / f"{s}.parquet" for s in SETS}


def _check_target(config: ExportConfig, out_dir: Path) -> bool:
    """True when ``out_dir`` already holds this very export; refuse a folder that holds
    another format or files that are not an export."""
    marker = markers.read(out_dir, "export")
    if marker is None and not out_dir.exists():
        return False
    if not out_dir.is_dir():
        raise UsageError(f"{out_dir} is a file: choose a folder for the export")
    if marker is None and not [p for p in out_dir.iterdir() if p.name != MARKERS]:
        return False  # empty, or only the lock this run holds
    if marker is None:
        raise UsageError(
            f"{out_dir} holds files that are not a doppel-data export: "
            "choose an empty or new folder"
        )
    held = marker.get("summary", {}).get("format")
    if held != config.format:
        raise UsageError(
            f"{out_dir} holds a --format {held} export: choose another folder "
            f"for --format {config.format}"
        )
    return markers.is_current(out_dir, "export", settings=_settings(config), inputs=_inputs(config))


def _write_manifests(out: Path, manifests: dict[str, pd.DataFrame], done: Exported) -> None:
    (out / MANIFEST).mkdir()
    for s, df in manifests.items():
        rows = df[list(schemas.MANIFEST.names)].assign(
            file_a=done.files[s][0], file_b=done.files[s][1]
        )
        table = pa.Table.from_pandas(rows, schema=MANIFEST_SCHEMA, preserve_index=False)
        write_table(table, out / MANIFEST / f"{s}.parquet")


def _croissant(config: ExportConfig, out: Path, done: Exported) -> None:
    card = json.loads((config.manifest_dir / "card.json").read_text())
    meta = card.get("publish", {})
    licenses = {str(r["license"]) for r in done.credited.values() if r["license"]}
    metadata = croissant.describe(
        out,
        {s: f"{MANIFEST}/{s}.parquet" for s in SETS},
        name=meta.get("name") or config.manifest_dir.resolve().name,
        description=meta.get("description") or croissant.DESCRIPTION,
        licenses=licenses,
        creators=meta.get("creators", []),
        version=__version__,
        extra_files=["credits.csv"],
        images=IMAGE_FOLDERS.get(config.format),  # an ids release has none
        shards="data/*.parquet" if config.format == "hf" else None,
    )
    croissant.write(out, metadata)


def run(config: ExportConfig, out_dir: Path, *, staging: Path) -> registry.Made:
    """Write the export of ``out_dir`` into ``staging``, which the registry swaps in whole
    (replacing an older one of the same format)."""
    missing = [s for s in SETS if not (config.manifest_dir / f"{s}.parquet").is_file()]
    if missing:
        raise UsageError(f"{config.manifest_dir}: no {missing[0]}.parquet; run `doppel-data split`")
    if _check_target(config, out_dir):
        log.info("%s: already exported with these settings", out_dir)
        return registry.Made(out_dir, unchanged=True)
    manifests = read_sets(config.manifest_dir, every=True)  # all checked first
    require_images(config.manifest_dir, manifests)  # before anything is written
    tmp = staging
    done = WRITERS[config.format](config, manifests, tmp)
    _write_manifests(tmp, manifests, done)
    credits.write(tmp, list(done.credited.values()))
    _croissant(config, tmp, done)
    checksums.write(tmp, checksums.files_under(tmp, skip=(checksums.FILE, f"{MARKERS}/")))
    summary = {
        "format": config.format,
        "images": len(done.credited),
        "pairs": {s: len(df) for s, df in manifests.items()},
    }
    unknown = sum(1 for r in done.credited.values() if not r["license"])
    log.info(
        "credits.csv: %s image files (%d without a license recorded)",
        f"{len(done.credited):,}",
        unknown,
    )
    return registry.Made(out_dir, summary, settings=_settings(config), inputs=_inputs(config))
