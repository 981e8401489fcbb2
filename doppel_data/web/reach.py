"""Is the host there at all? One request to each host a run will need, before any work.

A machine without network, or a mistyped address, is not a transient failure: retrying it
with backoff (and doing so for each of a build's scenes in turn) only delays the one line
that says so. So a stage that asks a host (crawl, discover, megascenes, hydrate, megadepth
``--megascenes``, and a build for every host its list needs) first sends each of them one
``HEAD /``, with no retry:

- its name does not resolve: one line naming the host, exit 3;
- nothing answers (the connection is refused, or not accepted within :data:`CONNECT_S`):
  one line naming the address, exit 3;
- any HTTP answer, whatever its status: the host is there. Later failures are the old case
  (:class:`doppel_data.web.http.PoliteClient` retries them), since that host answered once.

A host that answered is remembered for the process (:func:`answered`), so a build's scenes
ask nothing more.
"""

from __future__ import annotations

import logging
import socket
import threading
from collections.abc import Iterable
from urllib.parse import urlsplit

import requests

from doppel_data.errors import RemoteError

log = logging.getLogger(__name__)

CONNECT_S = 5.0  # seconds a host has to accept the connection
_ANSWERED: set[str] = set()  # hosts (scheme://netloc) that answered in this process
_LOCK = threading.Lock()


def origin(url: str) -> str:
    """``scheme://netloc`` of a URL: what is asked, and what is remembered."""
    parts = urlsplit(url)
    return f"{parts.scheme}://{parts.netloc}".lower()


def answered(url: str) -> bool:
    """Whether the host of ``url`` answered once in this process."""
    with _LOCK:
        return origin(url) in _ANSWERED


def mark_answered(url: str) -> None:
    """The host of ``url`` answered (any HTTP response)."""
    with _LOCK:
        _ANSWERED.add(origin(url))


def remote(url: str) -> str | None:
    """``url`` where it is an http(s) URL a stage would ask, or None (a local path; an
    ``s3://`` root gives its HTTPS endpoint itself: :func:`doppel_data.bucket.layout.
    s3_endpoint`)."""
    return url if url.startswith(("http://", "https://")) else None


def require(urls: Iterable[str], *, user_agent: str, timeout: float = 30.0) -> None:
    """One request to each host of ``urls`` (local paths skipped) that has not answered in
    this process; a host that cannot be reached raises :class:`RemoteError` (exit 3)."""
    hosts = dict.fromkeys(origin(u) for u in map(remote, urls) if u)
    for host in hosts:
        if host not in _ANSWERED:
            _probe(host, user_agent, timeout)


def _probe(host: str, user_agent: str, timeout: float) -> None:
    name = urlsplit(host).hostname
    try:
        requests.head(
            host + "/",
            headers={"User-Agent": user_agent},
            timeout=(min(CONNECT_S, timeout), timeout),
            allow_redirects=False,
        )
    except (requests.ReadTimeout, requests.exceptions.SSLError):
        pass  # it accepted the connection: there (slow, or its TLS is the request's problem)
    except (requests.ConnectionError, requests.Timeout) as e:
        if unresolvable(e):
            raise RemoteError(
                f"{name}: the host name does not resolve; check the address or the network "
                "(nothing was done)"
            ) from None
        why = f"no answer within {min(CONNECT_S, timeout):g} s"
        if "refused" in str(e).lower():
            why = "connection refused"
        raise RemoteError(
            f"nothing answers at {host}/ ({why}); check the address or the network "
            "(nothing was done)"
        ) from None
    log.debug("%s answers", host)
    mark_answered(host)


def unresolvable(error: BaseException) -> bool:
    """Whether a connection error is a DNS failure (anywhere in its chain of causes)."""
    seen: set[int] = set()
    todo: list[BaseException] = [error]
    while todo:
        e = todo.pop()
        if id(e) in seen:
            continue
        seen.add(id(e))
        if isinstance(e, socket.gaierror) or type(e).__name__ == "NameResolutionError":
            return True
        todo += [
            x
            for x in (e.__cause__, e.__context__, getattr(e, "reason", None), *e.args)
            if isinstance(x, BaseException)
        ]
    return False
