"""Where spread-out work runs, for every stage that spreads it: spawned local processes or a
Ray cluster. The build (a unit per scene and stage) and matches (a chunk of pairs per task)
start their pools, their orphan guard and Ray here, once."""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import signal
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from types import ModuleType

from doppel_data.errors import RemoteError, UsageError

# spawned, never forked: pycolmap, torch and threads don't survive fork
SPAWN = mp.get_context("spawn")
WATCH_S = 0.5
PR_SET_PDEATHSIG = 1


def usable_cores() -> int:
    """The cores this process may use: OMP_NUM_THREADS where set (Ray sets it to a task's
    CPUs), else the CPU affinity."""
    if os.environ.get("OMP_NUM_THREADS", "").isdigit():
        return max(1, int(os.environ["OMP_NUM_THREADS"]))
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def _die_with_parent() -> None:
    """Linux: the kernel sends SIGTERM to this process when its parent dies (instant, and
    works while native code holds the GIL; the thread below is the portable fallback)."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        pass


def watch_parent(parent: int) -> None:
    """Runs in each worker process: end it when the process that started it is gone (a
    SIGKILL of the parent runs no cleanup, and an orphan would go on writing)."""

    _die_with_parent()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(WATCH_S)
        os._exit(1)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def process_pool(workers: int) -> ProcessPoolExecutor:
    """``workers`` spawned processes that end with this one."""
    return ProcessPoolExecutor(
        max_workers=workers,
        mp_context=SPAWN,
        initializer=watch_parent,
        initargs=(os.getpid(),),
    )


def _answers(address: str | None) -> None:
    """A cluster's address (``host:port``, or ``ray://host:port``) accepts a connection within
    a few seconds, or one line, exit 3: Ray itself keeps trying for minutes."""
    if not address or address == "auto":
        return
    import socket

    where = address.removeprefix("ray://").rsplit("/", 1)[0]
    host, _, port = where.rpartition(":")
    if not host or not port.isdigit():
        raise UsageError(f"--address {address}: give host:port (or ray://host:port)")
    try:
        socket.create_connection((host, int(port)), timeout=5).close()
    except OSError as e:
        raise RemoteError(
            f"--address {address}: no Ray cluster answers there ({e.strerror or e}); start one "
            "with ray start --head, or leave --address out for a local one"
        ) from None


def start_ray(address: str | None) -> ModuleType:
    """Ray, connected once per process (to ``address``, or a local cluster); a missing
    extra is one line, exit 2."""
    try:
        import ray
    except ImportError:
        raise UsageError(
            "--executor ray: install the extra, pip install 'doppel-data[ray]'"
        ) from None
    if not ray.is_initialized():
        _answers(address)
        try:
            # no address: a local cluster of our own, as the help says, never one that
            # happens to run on this machine (Ray would join that by itself)
            ray.init(address=address or "local", log_to_driver=False, logging_level=logging.WARNING)
        except ConnectionError as e:
            raise RemoteError(
                f"--address {address}: no Ray cluster answers there ({e}); start one with "
                "ray start --head, or leave --address out for a local one"
            ) from None
    module: ModuleType = ray
    return module
