"""The MediaWiki Action API over ``mwclient.Site``, with our continuation and politeness.

``mwclient.Site`` is the transport: its session is ours (:class:`PoliteSession`: the
User-Agent with a contact, the gate's permits, Retry-After on 429/503/maxlag, bounded
retries, the redirect policy), and it logs in with a bot password when one is given. The
continuation loop is our own: mwclient 0.11's listings yield a page twice when ``iicontinue``
splits its imageinfo, so :meth:`MediaWikiAPI.query_pages` merges pages by id. Every call
sends ``maxlag=5``.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from typing import Any
from urllib.parse import urlsplit

import mwclient
import requests

from doppel_data.errors import RemoteError, UsageError
from doppel_data.scene.paths import http_url
from doppel_data.web.gates import Gate
from doppel_data.web.http import PoliteClient, Politeness
from doppel_data.web.names import COMMONS_API

log = logging.getLogger(__name__)

MAXLAG_S = 5
LIST_BATCH = 50  # the API renders at most 50 thumbnail URLs a request
SOFT_REDIRECT_TEMPLATES = ("Template:Category redirect",)


class PoliteSession(requests.Session):
    """The session mwclient sends through: every request is a :class:`PoliteClient` one."""

    def __init__(self, client: PoliteClient) -> None:
        super().__init__()
        self.client = client

    # narrower than Session.request on purpose: mwclient passes only these
    def request(  # type: ignore[override]
        self,
        method: str,
        url: str,
        params: Any = None,
        data: Any = None,
        headers: Any = None,
        **_: Any,
    ) -> requests.Response:
        with self.client.api_permit(url):
            return self.client.request(method, url, params=params, data=data, headers=headers)


def _site(api_url: str, session: PoliteSession) -> mwclient.Site:
    parts = urlsplit(api_url)
    path, _, script = parts.path.rpartition("/")
    if script != "api.php" or parts.scheme not in ("http", "https") or not parts.hostname:
        raise UsageError(f"--api-url {api_url}: give the wiki's api.php, e.g. {COMMONS_API}")
    return mwclient.Site(
        parts.netloc,
        path=path + "/",
        scheme=parts.scheme,
        pool=session,
        do_init=False,
        max_retries=0,
    )


class MediaWikiAPI:
    """``action=query`` against one wiki, one request at a time."""

    def __init__(self, url: str, client: PoliteClient) -> None:
        self.url = url
        self.client = client
        self.site = _site(url, PoliteSession(client))
        self.requests = 0

    def login(self, user: str, password: str) -> None:
        """Log in with a bot password (Special:BotPasswords): higher limits, same manners."""
        try:
            self.site.login(user, password)
        except mwclient.errors.LoginError as e:
            raise UsageError(f"login as {user} refused by {self.url}: {e.code}") from None
        log.info("logged in to %s as %s", self.url, user)

    def call(self, params: dict[str, Any]) -> dict[str, Any]:
        """One API request (Retry-After and maxlag waits happen in the session)."""
        params = {"formatversion": "2", "maxlag": MAXLAG_S, **params}
        action = params.pop("action", "query")
        self.requests += 1
        try:
            data = self.site.raw_api(action, http_method="GET", **params)
        except mwclient.errors.InvalidResponse:
            raise RemoteError(
                f"{self.url} answered with no JSON; is --api-url the wiki's api.php?"
            ) from None
        except requests.HTTPError as e:
            raise RemoteError(f"{self.url}: {e}") from None
        error = data.get("error")
        if error:
            raise RemoteError(f"API error {error.get('code')}: {error.get('info')}")
        answer: dict[str, Any] = data
        return answer

    def query(self, params: dict[str, Any]) -> Iterator[dict[str, Any]]:
        """Every response of a query, following ``continue`` until nothing is left."""
        cont: dict[str, Any] = {}
        while True:
            data = self.call({"action": "query", **params, **cont})
            yield data
            if "continue" not in data:
                return
            cont = data["continue"]

    def query_pages(
        self, params: dict[str, Any]
    ) -> tuple[dict[int, dict[str, Any]], dict[str, str]]:
        """Pages of a query merged by page id, and the redirects met (from title -> to)."""
        pages: dict[int, dict[str, Any]] = {}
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


def connect(
    api_url: str,
    politeness: Politeness,
    *,
    gate: Gate | None = None,
    user: str | None = None,
    password: str | None = None,
) -> MediaWikiAPI:
    """The API of one wiki, logged in when a bot password is given."""
    http_url(api_url)
    client = PoliteClient(politeness, allowed_hosts={urlsplit(api_url).hostname or ""}, gate=gate)
    api = MediaWikiAPI(api_url, client)
    if user and password:
        api.login(user, password)
    elif user or password:
        raise UsageError("--bot-user and --bot-password go together (Special:BotPasswords)")
    return api


def _merge(into: dict[str, Any], page: dict[str, Any]) -> None:
    """Continuation repeats a page with more of its props: extend lists, keep the rest."""
    for key, value in page.items():
        if isinstance(value, list) and isinstance(into.get(key), list):
            into[key].extend(v for v in value if v not in into[key])
        else:
            into.setdefault(key, value)


# --- the queries the crawler and discover send ------------------------------------------------
def category_page(title: str) -> dict[str, Any]:
    """A category with its counts, templates (soft redirects) and wikitext."""
    return {
        "titles": title,
        "redirects": 1,
        "prop": "info|categoryinfo|templates|revisions",
        "tltemplates": "|".join(SOFT_REDIRECT_TEMPLATES),
        "rvprop": "content",
        "rvslots": "main",
    }


def subcategory_listing(page_id: int) -> dict[str, Any]:
    return {
        "generator": "categorymembers",
        "gcmpageid": page_id,
        "gcmtype": "subcat",
        "gcmlimit": "max",
        "redirects": 1,
        "prop": "info|templates|categoryinfo",
        "tltemplates": "|".join(SOFT_REDIRECT_TEMPLATES),
    }


def file_listing(page_id: int, width: int | None, geometry: bool = False) -> dict[str, Any]:
    """Files of a category with url, sha1, size, mime, license and author; a thumbnail URL
    at ``width`` (None: originals, which allow bigger batches). With ``geometry``, also the
    EXIF (``commonmetadata``) and the wikitext (``{{Location}}``), in the same requests."""
    params: dict[str, Any] = {
        "generator": "categorymembers",
        "gcmpageid": page_id,
        "gcmtype": "file",
        "gcmlimit": LIST_BATCH if width else "max",
        "prop": "imageinfo",
        "iiprop": "url|sha1|size|mime|timestamp|extmetadata",
        "iiextmetadatafilter": "LicenseShortName|LicenseUrl|Artist",
    }
    if width:
        params["iiurlwidth"] = width
    if geometry:
        params.update(
            prop="imageinfo|revisions",
            rvprop="content",
            rvslots="main",
            iiprop=params["iiprop"] + "|commonmetadata",
        )
    return params


def page_text(page: dict[str, Any]) -> str:
    """The wikitext of a page fetched with ``prop=revisions&rvprop=content&rvslots=main``."""
    revs = page.get("revisions") or [{}]
    slots = revs[0].get("slots", {})
    return str(slots.get("main", {}).get("content", "") or revs[0].get("content", ""))
