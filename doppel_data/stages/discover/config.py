"""Settings of ``discover`` and ``check-landmarks`` (light: the CLI reads them)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from doppel_data.bucket.options import BucketConfig
from doppel_data.config import option
from doppel_data.scene.paths import http_url
from doppel_data.web.names import COMMONS_API


@dataclass(kw_only=True)
class DiscoverConfig(BucketConfig):
    """Where to look for landmarks: a wiki (seeds and search), or with --megascenes the
    MegaScenes index at --root."""

    megascenes: bool = option(
        False,
        help="Rank the MegaScenes scenes with direction subcategories, from its index at "
        "--root (no wiki; writes a landmark list once each row has a split).",
    )
    seed: list[str] = option([], help="Category to walk for landmarks (repeatable).")
    search: list[str] = option(
        [],
        help="Phrase to search category names for (repeatable; default: direction phrases "
        "in five languages, when no --seed is given).",
    )
    api_url: str = option(COMMONS_API, help="api.php of the wiki.")
    contact: str | None = option(
        None, envvar="DOPPEL_DATA_CONTACT", help="E-mail or URL for the User-Agent (Wikimedia)."
    )
    max_depth: int = option(2, min=0, help="How deep to walk seed categories.")
    limit: int = option(200, min=1, help="Search hits per phrase at most.")

    def check(self) -> None:
        http_url(self.api_url)

    def hosts(self) -> tuple[str, ...]:
        """The bucket's index with --megascenes, else the wiki."""
        return (self.root,) if self.megascenes else (self.api_url,)


@dataclass(kw_only=True)
class CheckConfig:
    """The landmark list to check."""

    landmarks: Path = option(help="CSV of scene,category,split.", argument=True)
    out: Path | None = option(
        None, help="Also write the results as CSV: the list's columns, then what was found."
    )
    api_url: str = option(COMMONS_API, help="api.php of the wiki.")
    contact: str | None = option(
        None, envvar="DOPPEL_DATA_CONTACT", help="E-mail or URL for the User-Agent (Wikimedia)."
    )

    def check(self) -> None:
        http_url(self.api_url)

    def hosts(self) -> tuple[str, ...]:
        return (self.api_url,)
