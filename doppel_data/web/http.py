"""HTTP with the manners Wikimedia asks for, shared by every stage that talks to a server.

- a User-Agent that names the tool and a contact;
- one API request at a time, at most ``max_downloads`` downloads at once;
- ``Retry-After`` honoured on 429, 503 and maxlag errors, and it pauses every thread;
- exponential backoff with jitter on 5xx and connection errors, bounded retries;
- a timeout on every request; redirects followed only to hosts the API named, same scheme.

``DOPPEL_DATA_SLEEP_SCALE`` (a float, default 1) scales every wait; tests set it low.
"""

from __future__ import annotations

import email.utils
import logging
import os
import random
import time
from collections.abc import Callable
from contextlib import AbstractContextManager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar
from urllib.parse import urljoin, urlsplit

import requests
from requests.__version__ import __version__ as requests_version

from doppel_data.errors import RemoteError, UsageError
from doppel_data.progress import progress_bar
from doppel_data.version import __version__
from doppel_data.web import reach
from doppel_data.web.gates import Gate, LocalGate
from doppel_data.web.reach import unresolvable

log = logging.getLogger(__name__)

WIKIMEDIA_DOMAINS = (
    "wikimedia.org",
    "wikipedia.org",
    "wikidata.org",
    "wiktionary.org",
    "wikibooks.org",
    "wikiquote.org",
    "wikisource.org",
    "wikivoyage.org",
    "wikinews.org",
    "mediawiki.org",
)
MAX_REDIRECTS = 5
BAR_BYTES = 8 << 20  # a download this large shows its progress


def is_wikimedia(url: str) -> bool:
    host = (urlsplit(url).hostname or "").lower()
    return any(host == d or host.endswith("." + d) for d in WIKIMEDIA_DOMAINS)


def user_agent(contact: str | None) -> str:
    """The User-Agent of the Wikimedia policy: tool/version (contact) library/version."""
    who = f" ({contact})" if contact else ""
    return f"doppel-data/{__version__}{who} requests/{requests_version}"


@dataclass(kw_only=True)
class Politeness:
    """How hard we may push a server."""

    contact: str | None = None
    timeout_s: float = 30.0
    max_retries: int = 5
    backoff_s: float = 1.0
    backoff_max_s: float = 60.0
    max_downloads: int = 2


def politeness_of(config: Any) -> Politeness:
    """The politeness of a stage's options: ``contact``, ``timeout``, ``retries`` and
    ``downloads`` (crawl, hydrate, megascenes share their names)."""
    return Politeness(
        contact=config.contact,
        timeout_s=config.timeout,
        max_retries=config.retries,
        max_downloads=config.downloads,
    )


class TransientError(Exception):
    """A failure worth another try (connection dropped, body truncated, 5xx)."""


def parse_retry_after(value: str | None, default: float) -> float:
    """Seconds to wait from a Retry-After header (seconds or an HTTP date)."""
    if not value:
        return default
    try:
        return max(0.0, float(value))
    except ValueError:
        pass
    try:
        when = email.utils.parsedate_to_datetime(value)
    except (TypeError, ValueError):
        return default
    return max(0.0, when.timestamp() - time.time())


class PoliteClient:
    """A requests session that every thread of a crawl shares."""

    def __init__(
        self,
        politeness: Politeness,
        *,
        allowed_hosts: set[str],
        sleep: Callable[[float], None] = time.sleep,
        gate: Gate | None = None,
    ) -> None:
        self.politeness = politeness
        self.allowed_hosts = {h.lower() for h in allowed_hosts}
        self.scale = float(os.environ.get("DOPPEL_DATA_SLEEP_SCALE", "1"))
        self._sleep = sleep
        self._session = requests.Session()
        adapter = requests.adapters.HTTPAdapter(pool_maxsize=max(4, politeness.max_downloads))
        self._session.mount("http://", adapter)
        self._session.mount("https://", adapter)
        self._session.headers["User-Agent"] = user_agent(politeness.contact)
        self.gate: Gate = gate or LocalGate.for_threads(politeness.max_downloads)
        self.requests_sent = 0

    def allow_host(self, url: str) -> None:
        """Let redirects reach the host of a URL the API returned (the upload host)."""
        host = urlsplit(url).hostname
        if host:
            self.allowed_hosts.add(host.lower())

    def pause(self, seconds: float, why: str, url: str = "") -> None:
        """Hold every request to that host for ``seconds`` (already scaled)."""
        self.gate.pause(urlsplit(url).hostname or "", seconds)
        log.warning("pausing all requests for %.1f s: %s", seconds, why)

    def _wait_pause(self, url: str) -> None:
        host = urlsplit(url).hostname or ""
        while (left := self.gate.pause_left(host)) > 0:
            self._sleep(min(left, 1.0))

    def api_permit(self, url: str) -> AbstractContextManager[None]:
        """One API request at a time to this host (across the cluster with a Ray gate)."""
        return self.gate.api(urlsplit(url).hostname or "")

    def download_permit(self, url: str) -> AbstractContextManager[None]:
        return self.gate.download(urlsplit(url).hostname or "")

    def _backoff(self, attempt: int) -> float:
        p = self.politeness
        base = min(p.backoff_max_s, p.backoff_s * 2.0**attempt)
        return base * random.uniform(0.5, 1.0) * self.scale

    def get(self, url: str, params: dict[str, Any] | None = None) -> requests.Response:
        return self.request("GET", url, params=params)

    def request(
        self,
        method: str,
        url: str,
        *,
        params: dict[str, Any] | None = None,
        data: Any = None,
        headers: dict[str, Any] | None = None,
    ) -> requests.Response:
        """A request with retries; returns the last response (maybe 4xx), body fully read.
        Retry-After on 429, 503 and database lag (maxlag) pauses every request to the host."""

        def once() -> requests.Response | Again:
            resp = self._following(method, url, params, data, headers)
            if "X-Database-Lag" in resp.headers:
                return Again("maxlag", pause=True, retry_after=resp.headers.get("Retry-After"))
            return _again(resp.status_code, resp.headers.get("Retry-After")) or resp

        return self._retrying(url, once)

    def _retrying(self, url: str, once: Callable[[], T | Again]) -> T:
        """``once`` until it gives a result: every failure waited out as the policy says (a
        backoff, or a pause of every request to the host for Retry-After), at most
        ``max_retries`` times. A host that refuses the connection and never answered in
        this process is not retried; one that refused every retry is the network's failure
        (exit 3, as a name that does not resolve), named as such."""
        last = Again("no attempt")
        for attempt in range(self.politeness.max_retries + 1):
            self._wait_pause(url)
            try:
                got = once()
            except TransientError as e:
                got = Again(str(e), refused="refused" in str(e).lower())
                if got.refused and not reach.answered(url):
                    last = got
                    break  # retries are for a host that answered once, then failed
            if not isinstance(got, Again):
                return got
            last = got
            if got.pause:
                wait = parse_retry_after(got.retry_after, default=5.0)
                self.pause(
                    wait * self.scale, f"{got.why} with Retry-After {wait:g} s from {url}", url
                )
            else:
                wait = self._backoff(attempt)
                log.info("retrying %s in %.1f s (%s)", url, wait, got.why)
                self._sleep(wait)
        if last.why == "maxlag":
            raise RemoteError(f"{url} stayed lagged (maxlag) after every retry; try later")
        if last.refused:
            where = f"{urlsplit(url).scheme}://{urlsplit(url).netloc}/"
            after = f" after {attempt} retries" if attempt else ""
            raise RemoteError(
                f"nothing answers at {where} (connection refused{after}); check the address "
                "or the network"
            )
        raise RemoteError(
            f"{url} still failing after {self.politeness.max_retries} retries ({last.why}); "
            "the server may be down or rate-limiting, try again later"
        )

    def _following(
        self,
        method: str,
        url: str,
        params: dict[str, Any] | None,
        data: Any,
        headers: dict[str, Any] | None,
    ) -> requests.Response:
        for _ in range(MAX_REDIRECTS + 1):
            try:
                self.requests_sent += 1
                resp = self._session.request(
                    method,
                    url,
                    params=params,
                    data=data,
                    headers=headers,
                    timeout=self.politeness.timeout_s,
                    allow_redirects=False,
                )
                reach.mark_answered(url)
                _ = resp.content  # read the body inside the retry loop: truncation raises here
            except (requests.ConnectionError, requests.Timeout) as e:
                if unresolvable(e):  # a name that does not resolve won't after a backoff
                    host = urlsplit(url).hostname
                    raise RemoteError(
                        f"{host}: the host name does not resolve; check the URL or the network"
                    ) from None
                raise TransientError(f"{type(e).__name__}: {e}") from e
            except requests.exceptions.ChunkedEncodingError as e:
                raise TransientError(f"truncated body: {e}") from e
            if resp.status_code not in (301, 302, 303, 307, 308):
                return resp
            target = urljoin(resp.url, resp.headers.get("Location", ""))
            self._check_redirect(url, target)
            url, params, data = target, None, None
            method = "GET" if resp.status_code in (301, 302, 303) else method
        raise RemoteError(f"more than {MAX_REDIRECTS} redirects from {url}")

    def save(self, url: str, dest: Path, *, validators: dict[str, str] | None = None) -> Saved:
        """Stream ``url`` into ``dest`` through ``dest.partial``, renamed at the end; a partial
        file left by a dropped connection or a killed run is resumed with a Range request
        where the server allows. With the ``validators`` of an earlier copy (its ETag and
        Last-Modified), a 304 keeps that copy. The same retries, pauses and permits as
        :meth:`request`; a missing file (404, 403) raises :class:`NotFound`."""
        partial = dest.with_name(dest.name + ".partial")

        def once() -> Saved | Again:
            with self.download_permit(url):
                return self._stream(url, dest, partial, validators)

        return self._retrying(url, once)

    def _stream(
        self, url: str, dest: Path, partial: Path, validators: dict[str, str] | None
    ) -> Saved | Again:
        """One attempt: the saved file, or why another is worth it."""
        have = partial.stat().st_size if partial.exists() else 0
        headers: dict[str, str] = {}
        if have:
            headers["Range"] = f"bytes={have}-"
        elif validators and dest.exists():
            if validators.get("etag"):
                headers["If-None-Match"] = validators["etag"]
            if validators.get("last_modified"):
                headers["If-Modified-Since"] = validators["last_modified"]
        try:
            self.requests_sent += 1
            with self._session.get(
                url,
                headers=headers,
                stream=True,
                timeout=self.politeness.timeout_s,
                allow_redirects=False,
            ) as resp:
                reach.mark_answered(url)
                if resp.status_code == 304:
                    return Saved(dest, 0, dict(validators or {}), fetched=False)
                if resp.status_code == 416 and have:  # the partial file is stale: start again
                    partial.unlink()
                    return Again("HTTP 416")
                if resp.status_code in (403, 404, 410):
                    raise NotFound(f"{url}: HTTP {resp.status_code}, no such file")
                again = _again(resp.status_code, resp.headers.get("Retry-After"))
                if again is not None:
                    return again
                if resp.status_code not in (200, 206):
                    raise RemoteError(f"{url}: unexpected HTTP {resp.status_code}")
                written = _write_body(resp, partial, append=resp.status_code == 206)
                found = {
                    "etag": resp.headers.get("ETag", ""),
                    "last_modified": resp.headers.get("Last-Modified", ""),
                }
        except (requests.ConnectionError, requests.Timeout) as e:
            if unresolvable(e):
                host = urlsplit(url).hostname
                raise RemoteError(
                    f"{host}: the host name does not resolve; check the URL or the network"
                ) from None
            raise TransientError(f"{type(e).__name__}: {e}") from e
        except requests.exceptions.ChunkedEncodingError as e:
            raise TransientError(f"truncated body: {e}") from e
        partial.replace(dest)
        return Saved(dest, written, found, fetched=True)

    def _check_redirect(self, source: str, target: str) -> None:
        src, dst = urlsplit(source), urlsplit(target)
        if dst.scheme != src.scheme:
            raise RemoteError(f"refusing redirect from {source} to another scheme: {target}")
        if (dst.hostname or "").lower() not in self.allowed_hosts:
            raise RemoteError(f"refusing redirect from {source} to an unknown host: {target}")


T = TypeVar("T")


@dataclass(frozen=True)
class Again:
    """Why an attempt is worth another: a pause for the host (429, 503, maxlag: Retry-After)
    or a backoff (5xx, a dropped connection)."""

    why: str
    pause: bool = False
    retry_after: str | None = None
    refused: bool = False  # the connection was refused


def _again(status: int, retry_after: str | None) -> Again | None:
    """The retry a response status asks for, or None for a final answer."""
    if status in (429, 503):
        return Again(f"HTTP {status}", pause=True, retry_after=retry_after)
    if status >= 500:
        return Again(f"HTTP {status}")
    return None


class NotFound(UsageError):
    """The server has no such file (404, 403 or 410)."""


@dataclass(frozen=True)
class Saved:
    """A file :meth:`PoliteClient.save` put in place: its bytes this time, its validators."""

    path: Path
    bytes: int
    validators: dict[str, str]
    fetched: bool


def _write_body(resp: requests.Response, partial: Path, *, append: bool) -> int:
    """Stream a body to the partial file; a body shorter than its Content-Length (a dropped
    connection) is kept for the next attempt to resume."""
    partial.parent.mkdir(parents=True, exist_ok=True)
    expected = resp.headers.get("Content-Length")
    size = int(expected) if expected is not None else 0
    written = 0
    name = partial.name.removesuffix(".partial")
    # a large file (the MegaScenes index, a scene's database) gets a progress bar
    bar = progress_bar(f"downloading {name}", total=size if size >= BAR_BYTES else 0, unit="B")
    with bar as advance, open(partial, "ab" if append else "wb") as f:
        for chunk in resp.iter_content(1 << 16):
            f.write(chunk)
            written += len(chunk)
            advance(len(chunk))
    if expected is not None and written < int(expected):
        raise TransientError(f"body cut short: {written:,} of {int(expected):,} bytes")
    return written


def require_contact(url: str, contact: str | None) -> None:
    """Wikimedia blocks anonymous tools; refuse to crawl its hosts without a contact."""
    if is_wikimedia(url) and not contact:
        raise UsageError(
            f"{urlsplit(url).hostname} is a Wikimedia host: give a contact e-mail or URL with "
            "--contact or DOPPEL_DATA_CONTACT (their User-Agent policy requires one)"
        )
