"""Settings of ``doppel-data crawl`` (light: the CLI reads them for its help)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from doppel_data.config import option
from doppel_data.labels.geo import GeoConfig
from doppel_data.scene.paths import http_url
from doppel_data.web.names import COMMONS_API, slug
from doppel_data.web.options import Manners

THUMB_STEPS = (250, 330, 500, 960, 1280, 1920, 3840)


@dataclass(kw_only=True)
class CrawlConfig(GeoConfig, Manners):
    """What to crawl and how politely. Without --lat and --lon, the landmark's position is
    the root category's {{Object location}}, if it has one (docs/labels.md)."""

    category: str = option(
        help="Commons category to crawl, with or without 'Category:'.", argument=True
    )
    api_url: str = option(COMMONS_API, help="api.php of the wiki to crawl.")
    bot_user: str | None = option(
        None,
        envvar="DOPPEL_DATA_BOT_USER",
        key=False,
        help="Log in as this bot-password user (Special:BotPasswords, e.g. Me@crawler).",
    )
    bot_password: str | None = option(
        None,
        envvar="DOPPEL_DATA_BOT_PASSWORD",
        key=False,
        help="The bot password of --bot-user (better from the environment).",
    )
    scene: str | None = option(None, help="Scene folder name (default: a slug of the category).")
    width: int = option(1280, help=f"Thumbnail width, one of {', '.join(map(str, THUMB_STEPS))}.")
    original: bool = option(False, help="Download originals (sha1-checked) instead of thumbnails.")
    max_depth: int = option(
        4, min=0, help="How deep to follow subcategories (0: the category only)."
    )
    max_images: int | None = option(None, min=1, help="Download at most this many images.")
    all_images: bool = option(False, help="Also download images without a direction label.")
    directions: Path | None = option(
        None, help="CSV of category,direction overriding detection (empty direction: none)."
    )
    dry_run: bool = option(
        False, help="Print the category tree with labels and counts; no files.", key=False
    )
    max_pixels: int = option(60_000_000, min=1, help="Refuse images with more pixels (bomb guard).")
    retry_failed: bool = option(False, help="Fetch again downloads recorded as failed.", key=False)
    force: bool = option(
        False, help="List the categories again even if a finished crawl exists.", key=False
    )
    trust_counts: bool = option(
        True, help="Send no request for categories the wiki counts as empty (counts can drift)."
    )

    def check(self) -> None:  # GeoConfig's own check runs too (config.check, along the MRO)
        http_url(self.api_url)

    def hosts(self) -> tuple[str, ...]:
        """What the run asks (checked to answer before any work: doppel_data.web.reach)."""
        return (self.api_url,)

    def scene_name(self) -> str:
        return self.scene or slug(self.category)
