"""How to reach the MegaScenes bucket: the options ``megascenes`` and ``discover
--megascenes`` share (light: the CLI reads them for its help)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from doppel_data.bucket.layout import HTTPS_ROOT
from doppel_data.config import option, option_like
from doppel_data.web.options import Manners


def default_cache() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "doppel-data" / "megascenes"


ROOT_HELP = (
    "The MegaScenes bucket: a local mirror folder, its HTTPS address or s3://megascenes/ "
    "(anonymous)."
)
CACHE_HELP = "Where the index and categories.json are kept between runs (revalidated)."
DOWNLOADS_HELP = (
    "Downloads at once. 8 by default: the bucket is S3, which serves thousands of "
    "requests a second per prefix; Wikimedia's limit of 2 is for Wikimedia's servers."
)


@dataclass(kw_only=True)
class BucketConfig(Manners):
    """How to reach the bucket (megascenes and discover --megascenes share these): the
    crawl's manners, with the bucket's own defaults for how many downloads at once and how
    long to wait."""

    root: str = option(HTTPS_ROOT, help=ROOT_HELP, key=False)
    cache: Path = option(default_cache(), help=CACHE_HELP, key=False)
    downloads: int = option_like(Manners, "downloads", default=8, max=64, help=DOWNLOADS_HELP)
    timeout: float = option_like(Manners, "timeout", default=60.0)

    def hosts(self) -> tuple[str, ...]:
        """What the run asks (checked to answer before any work: doppel_data.web.reach); a
        mirror folder asks nothing."""
        if self.root.startswith("s3://"):
            from doppel_data.bucket.layout import s3_endpoint

            return (s3_endpoint(self.root),)
        return (self.root,)
