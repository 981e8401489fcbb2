"""Settings of ``doppel-data hydrate`` (light: the CLI reads them for its help)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from doppel_data.bucket.layout import HTTPS_ROOT
from doppel_data.config import option
from doppel_data.scene.paths import http_url
from doppel_data.web.names import COMMONS_API
from doppel_data.web.options import Manners


@dataclass(kw_only=True)
class HydrateConfig(Manners):
    """Which ids release to rebuild, and from where."""

    release: Path = option(help="An ids release (export --format ids).", argument=True)
    api_url: str = option(COMMONS_API, help="api.php of the wiki the Commons photos are on.")
    local: Path | None = option(
        None, help="Folder holding your copies of the release's local photos (found by sha1)."
    )
    megadepth: Path | None = option(
        None, help="Folder holding your MegaDepth photos (found by sha1)."
    )
    megascenes: str = option(
        HTTPS_ROOT,
        help="The MegaScenes bucket for photos the release names by key: its HTTPS address "
        "or a local mirror.",
        key=False,
    )
    drop_missing: bool = option(
        False,
        help="Write the manifests without the pairs of photos that are missing or refused "
        "(recorded in card.json), instead of exit 1.",
    )

    def check(self) -> None:
        http_url(self.api_url)
