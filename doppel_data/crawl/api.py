"""The few MediaWiki Action API calls the crawler needs, with its own continuation loop.

mwclient 0.11 yields pages twice when ``iicontinue`` appears and sends no ``maxlag``, so this
talks to ``api.php`` through :class:`~doppel_data.http.PoliteClient` directly.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from typing import Any

from doppel_data.errors import RemoteError
from doppel_data.http import PoliteClient, parse_retry_after

log = logging.getLogger(__name__)

MAXLAG_S = 5


class MediaWikiAPI:
    """``action=query`` against one wiki, one request at a time."""

    def __init__(self, url: str, client: PoliteClient) -> None:
        self.url = url
        self.client = client
        self.requests = 0

    def call(self, params: dict[str, Any]) -> dict[str, Any]:
        """One API request; maxlag errors wait as Retry-After says and try again."""
        full = {"format": "json", "formatversion": "2", "maxlag": MAXLAG_S, **params}
        for _ in range(self.client.politeness.max_retries + 1):
            with self.client.api_permit(self.url):
                self.requests += 1
                resp = self.client.get(self.url, full)
            try:
                data = resp.json()
            except ValueError as e:
                raise RemoteError(
                    f"{self.url} answered HTTP {resp.status_code} with no JSON; is --api-url "
                    "the wiki's api.php?"
                ) from e
            error = data.get("error")
            if not error:
                return data
            if error.get("code") == "maxlag":
                wait = parse_retry_after(resp.headers.get("Retry-After"), default=5.0)
                why = f"maxlag: {error.get('info', '')}"
                self.client.pause(wait * self.client.scale, why, self.url)
                continue
            raise RemoteError(f"API error {error.get('code')}: {error.get('info')}")
        raise RemoteError(f"{self.url} stayed lagged (maxlag) after every retry; try later")

    def query(self, params: dict[str, Any]) -> Iterator[dict[str, Any]]:
        """Every response of a query, following ``continue`` until nothing is left."""
        cont: dict[str, Any] = {}
        while True:
            data = self.call({"action": "query", **params, **cont})
            yield data
            if "continue" not in data:
                return
            cont = data["continue"]

    def query_pages(self, params: dict[str, Any]) -> tuple[dict[int, dict], dict[str, str]]:
        """Pages of a query merged by page id, and the redirects met (from title -> to)."""
        pages: dict[int, dict] = {}
        redirects: dict[str, str] = {}
        missing = -1
        for data in self.query(params):
            q = data.get("query", {})
            for r in q.get("redirects", []):
                redirects[r["from"]] = r["to"]
            for page in q.get("pages", []):
                pid = page.get("pageid")
                if pid is None:  # a missing page: key it by a negative id
                    pid, missing = missing, missing - 1
                _merge(pages.setdefault(pid, {}), page)
        return pages, redirects


def _merge(into: dict, page: dict) -> None:
    """Continuation repeats a page with more of its props: extend lists, keep the rest."""
    for key, value in page.items():
        if isinstance(value, list) and isinstance(into.get(key), list):
            into[key].extend(v for v in value if v not in into[key])
        else:
            into.setdefault(key, value)
