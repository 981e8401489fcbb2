"""Settings of ``doppel-data export`` (light: the CLI reads them for its help)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from doppel_data.config import option


@dataclass(kw_only=True)
class ExportConfig:
    """Where and how to write the export."""

    manifest_dir: Path = option(help="A folder written by `doppel-data split`.", argument=True)
    format: str = option(
        "doppelgangers",
        choices=("doppelgangers",),
        help="Export format; only doppelgangers so far.",
    )
    copy: bool = option(False, help="Copy images (and match files) instead of linking them.")
    matches: str | None = option(
        None,
        choices=("loftr", "colmap"),
        help="Also write loftr_matches/<set folder>/<idx>.npy from the match files that "
        "`doppel-data matches M --matcher ...` computed.",
    )
