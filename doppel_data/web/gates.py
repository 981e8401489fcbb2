"""Politeness permits shared across threads, processes and a Ray cluster: one API request at
a time and a bounded number of downloads per host, and Retry-After pauses that hold every
request to a host. The HTTP client (:mod:`doppel_data.web.http`) asks a gate before each
request; a build hands every crawl the same gate (:mod:`doppel_data.stages.build`)."""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Iterator
from contextlib import AbstractContextManager
from typing import Any, Protocol


class Gate(Protocol):
    """Politeness permits, keyed by host: one API request at a time and at most
    ``max_downloads`` downloads to a host, and a pause (Retry-After) that holds every request
    to it. :class:`LocalGate` serves the threads of one process or, over a multiprocessing
    manager, a local pool; a Ray build passes a gate backed by one actor. All of them count
    with :class:`Permits`, so local and cluster builds obey the same limits."""

    def api(self, host: str) -> AbstractContextManager[None]: ...

    def download(self, host: str) -> AbstractContextManager[None]: ...

    def pause(self, host: str, seconds: float) -> None: ...

    def pause_left(self, host: str) -> float: ...


class Permits:
    """The counting behind every gate: permits per (kind, host), pauses per host, peaks."""

    def __init__(self, max_downloads: int) -> None:
        self.limits = {"api": 1, "download": max_downloads}
        self._held: dict[tuple[str, str], int] = {}
        self._pauses: dict[str, float] = {}
        self._peak: dict[str, int] = {"api": 0, "downloads": 0}
        self._cond = threading.Condition()

    def acquire(self, kind: str, host: str, timeout: float) -> bool:
        """Take a permit, waiting at most ``timeout`` seconds; False when none came free."""
        key = (kind, host)
        with self._cond:
            ok = self._cond.wait_for(
                lambda: self._held.get(key, 0) < self.limits[kind], timeout=timeout
            )
            if ok:
                self._held[key] = self._held.get(key, 0) + 1
                name = "api" if kind == "api" else "downloads"
                self._peak[name] = max(self._peak[name], self._held[key])
            return ok

    def release(self, kind: str, host: str) -> None:
        with self._cond:
            self._held[(kind, host)] -= 1
            self._cond.notify_all()

    def pause(self, host: str, seconds: float) -> None:
        with self._cond:
            self._pauses[host] = max(self._pauses.get(host, 0.0), time.time() + seconds)

    def pause_left(self, host: str) -> float:
        with self._cond:
            return self._pauses.get(host, 0.0) - time.time()

    def stats(self) -> dict[str, int]:
        """The most permits of each kind held at once for one host."""
        with self._cond:
            return dict(self._peak)


class LocalGate:
    """A :class:`Gate` over a :class:`Permits`: in this process, or a manager's proxy of one
    shared by a local pool's processes, or a Ray actor's handle (see doppel_data.stages.build)."""

    def __init__(self, permits: Any, *, wait_s: float = 1.0) -> None:
        self.permits = permits
        self.wait_s = wait_s

    @classmethod
    def for_threads(cls, max_downloads: int) -> LocalGate:
        return cls(Permits(max_downloads))

    @contextlib.contextmanager
    def _permit(self, kind: str, host: str) -> Iterator[None]:
        while not self.permits.acquire(kind, host, self.wait_s):
            pass
        try:
            yield
        finally:
            self.permits.release(kind, host)

    def api(self, host: str) -> AbstractContextManager[None]:
        return self._permit("api", host)

    def download(self, host: str) -> AbstractContextManager[None]:
        return self._permit("download", host)

    def pause(self, host: str, seconds: float) -> None:
        self.permits.pause(host, seconds)

    def pause_left(self, host: str) -> float:
        return float(self.permits.pause_left(host))
