"""The options of a stage that downloads from a wiki with the crawl's manners (crawl,
hydrate), declared once (light: the CLI reads them for its help)."""

from __future__ import annotations

from dataclasses import dataclass

from doppel_data.config import option


@dataclass(kw_only=True)
class Manners:
    """Who we are and how hard we push (:func:`doppel_data.web.http.politeness_of`)."""

    contact: str | None = option(
        None,
        envvar="DOPPEL_DATA_CONTACT",
        help="E-mail or URL for the User-Agent; required on Wikimedia hosts.",
        key=False,
    )
    downloads: int = option(
        2, min=1, max=16, help="Downloads at once (at most 2 on Wikimedia hosts).", key=False
    )
    timeout: float = option(
        30.0, min=0.1, max=3600, help="Seconds before one request times out.", key=False
    )
    retries: int = option(
        5, min=0, max=100, help="Retries of a request that failed transiently.", key=False
    )
