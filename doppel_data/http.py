"""HTTP with the manners Wikimedia asks for, shared by every stage that talks to a server.

- a User-Agent that names the tool and a contact;
- one API request at a time, at most ``max_downloads`` downloads at once;
- ``Retry-After`` honoured on 429, 503 and maxlag errors, and it pauses every thread;
- exponential backoff with jitter on 5xx and connection errors, bounded retries;
- a timeout on every request; redirects followed only to hosts the API named, same scheme.

``DOPPEL_DATA_SLEEP_SCALE`` (a float, default 1) scales every wait; tests set it low.
"""

from __future__ import annotations

import contextlib
import email.utils
import logging
import os
import random
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from urllib.parse import urljoin, urlsplit

import requests

from doppel_data import __version__
from doppel_data.errors import RemoteError, UsageError

log = logging.getLogger(__name__)

WIKIMEDIA_DOMAINS = (
    "wikimedia.org", "wikipedia.org", "wikidata.org", "wiktionary.org", "wikibooks.org",
    "wikiquote.org", "wikisource.org", "wikivoyage.org", "wikinews.org", "mediawiki.org",
)  # fmt: skip
MAX_REDIRECTS = 5


def is_wikimedia(url: str) -> bool:
    host = (urlsplit(url).hostname or "").lower()
    return any(host == d or host.endswith("." + d) for d in WIKIMEDIA_DOMAINS)


def user_agent(contact: str | None) -> str:
    """The User-Agent of the Wikimedia policy: tool/version (contact) library/version."""
    who = f" ({contact})" if contact else ""
    return f"doppel-data/{__version__}{who} requests/{requests.__version__}"


@dataclass(kw_only=True)
class Politeness:
    """How hard we may push a server."""

    contact: str | None = None
    timeout_s: float = 30.0
    max_retries: int = 5
    backoff_s: float = 1.0
    backoff_max_s: float = 60.0
    max_downloads: int = 2


class LocalGate:
    """Permits within one process: one API request at a time, ``max_downloads`` downloads,
    and a pause (Retry-After) that holds every thread. A build on a Ray cluster swaps in a
    gate backed by one actor so that the same rules hold across machines."""

    def __init__(self, max_downloads: int, *, api_lock=None, downloads=None, pauses=None) -> None:
        """The defaults serve threads; pass manager objects to share across processes."""
        self._api = api_lock or threading.Lock()
        self._downloads = downloads or threading.BoundedSemaphore(max_downloads)
        self._pauses = pauses if pauses is not None else {}

    @contextlib.contextmanager
    def api(self, host: str) -> Iterator[None]:
        with self._api:
            yield

    @contextlib.contextmanager
    def download(self, host: str) -> Iterator[None]:
        with self._downloads:
            yield

    def pause(self, host: str, seconds: float) -> None:
        self._pauses[host] = max(self._pauses.get(host, 0.0), time.time() + seconds)

    def pause_left(self, host: str) -> float:
        return self._pauses.get(host, 0.0) - time.time()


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
        gate: LocalGate | None = None,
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
        self.gate = gate or LocalGate(politeness.max_downloads)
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

    def api_permit(self, url: str):
        """One API request at a time to this host (across the cluster with a Ray gate)."""
        return self.gate.api(urlsplit(url).hostname or "")

    def download_permit(self, url: str):
        return self.gate.download(urlsplit(url).hostname or "")

    def _backoff(self, attempt: int) -> float:
        p = self.politeness
        base = min(p.backoff_max_s, p.backoff_s * 2**attempt)
        return base * random.uniform(0.5, 1.0) * self.scale

    def get(self, url: str, params: dict | None = None) -> requests.Response:
        """GET with retries; returns the last response (maybe 4xx), body fully read."""
        last = "no attempt"
        for attempt in range(self.politeness.max_retries + 1):
            self._wait_pause(url)
            try:
                resp = self._get_following(url, params)
            except TransientError as e:
                last = str(e)
                wait = self._backoff(attempt)
                log.info("retrying %s in %.1f s (%s)", url, wait, last)
                self._sleep(wait)
                continue
            if resp.status_code in (429, 503):
                wait = parse_retry_after(resp.headers.get("Retry-After"), default=5.0)
                last = f"HTTP {resp.status_code}"
                self.pause(wait * self.scale, f"{last} with Retry-After {wait:g} s from {url}", url)
                continue
            if resp.status_code >= 500:
                last = f"HTTP {resp.status_code}"
                self._sleep(self._backoff(attempt))
                continue
            return resp
        raise RemoteError(
            f"{url} still failing after {self.politeness.max_retries} retries ({last}); "
            "the server may be down or rate-limiting, try again later"
        )

    def _get_following(self, url: str, params: dict | None) -> requests.Response:
        for _ in range(MAX_REDIRECTS + 1):
            try:
                self.requests_sent += 1
                resp = self._session.get(
                    url, params=params, timeout=self.politeness.timeout_s, allow_redirects=False
                )
                _ = resp.content  # read the body inside the retry loop: truncation raises here
            except (requests.ConnectionError, requests.Timeout) as e:
                raise TransientError(f"{type(e).__name__}: {e}") from e
            except requests.exceptions.ChunkedEncodingError as e:
                raise TransientError(f"truncated body: {e}") from e
            if resp.status_code not in (301, 302, 303, 307, 308):
                return resp
            target = urljoin(resp.url, resp.headers.get("Location", ""))
            self._check_redirect(url, target)
            url, params = target, None
        raise RemoteError(f"more than {MAX_REDIRECTS} redirects from {url}")

    def _check_redirect(self, source: str, target: str) -> None:
        src, dst = urlsplit(source), urlsplit(target)
        if dst.scheme != src.scheme:
            raise RemoteError(f"refusing redirect from {source} to another scheme: {target}")
        if (dst.hostname or "").lower() not in self.allowed_hosts:
            raise RemoteError(f"refusing redirect from {source} to an unknown host: {target}")


def require_contact(url: str, contact: str | None) -> None:
    """Wikimedia blocks anonymous tools; refuse to crawl its hosts without a contact."""
    if is_wikimedia(url) and not contact:
        raise UsageError(
            f"{urlsplit(url).hostname} is a Wikimedia host: give a contact e-mail or URL with "
            "--contact or DOPPEL_DATA_CONTACT (their User-Agent policy requires one)"
        )
