"""How to reach the MegaScenes bucket: the options ``megascenes`` and ``discover
--megascenes`` share (light: the CLI reads them for its help)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from doppel_data.bucket.layout import HTTPS_ROOT
from doppel_data.config import option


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
class BucketConfig:
    """How to reach the bucket (megascenes and discover --megascenes share these)."""

    root: str = option(HTTPS_ROOT, help=ROOT_HELP, key=False)
    cache: Path = option(default_cache(), help=CACHE_HELP, key=False)
    contact: str | None = option(
        None,
        envvar="DOPPEL_DATA_CONTACT",
        help="E-mail or URL for the User-Agent.",
        key=False,
    )
    downloads: int = option(8, min=1, max=64, help=DOWNLOADS_HELP, key=False)
    timeout: float = option(
        60.0, min=0.1, max=3600, help="Seconds before one request times out.", key=False
    )
    retries: int = option(
        5, min=0, max=100, help="Retries of a request that failed transiently.", key=False
    )
