"""Settings of ``doppel-data remove`` (light: the CLI reads them for its help)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from doppel_data.config import option


@dataclass(kw_only=True)
class RemoveConfig:
    """Which photos to take out of a manifest folder (a takedown)."""

    manifest_dir: Path = option(help="Manifest folder (split's --out).", argument=True)
    titles: Path = option(
        help="File of the photos to remove: a Commons title (File:... or the bare file "
        "name) or an image id (commons:123) a line; # starts a comment."
    )
    note: str | None = option(
        None, help="Recorded with the removal in card.json (e.g. where the request came from)."
    )
