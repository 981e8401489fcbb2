"""Settings of ``doppel-data export`` (light: the CLI reads them for its help)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from doppel_data.config import option
from doppel_data.publish.matcher_names import MATCHERS

FORMATS = ("doppelgangers", "doppelgangers-plusplus", "hf", "ids", "hloc")


@dataclass(kw_only=True)
class ExportConfig:
    """Where and how to write the export."""

    manifest_dir: Path = option(help="A folder written by `doppel-data split`.", argument=True)
    format: str = option(
        "doppelgangers",
        choices=FORMATS,
        help="doppelgangers: the official training code's layout; doppelgangers-plusplus: "
        "the layout Doppelgangers++ reads (ROOT/pairs_metadata, ROOT/doppelgangers/images); "
        "hf: Hugging Face parquet shards with the images embedded; ids: every photo named "
        "exactly and none shipped, for doppel-data hydrate; hloc: hloc's pairs, features.h5 "
        "and matches.h5 from --matches (docs/publish.md, docs/matches.md).",
    )
    copy: bool = option(
        False, help="Copy images (and match files) instead of linking them (not for hf)."
    )
    matches: str | None = option(
        None,
        choices=tuple(MATCHERS),
        help="Also write loftr_matches/<set folder>/<idx>.npy from the match files that "
        "`doppel-data matches M --matcher ...` computed (doppelgangers formats); the "
        "matches hloc's files hold (hloc).",
    )
    shard_mb: int = option(
        500, min=1, help="hf: a parquet shard holds at most about this many MB of images."
    )
