"""One writer per folder: a lock file that names its holder, released when the holder dies.

Every stage that writes a scene (or another output folder) holds ``<folder>/.doppel/lock``
while it runs. The lock is an ``flock`` on that file, so the kernel drops it when its
process ends however it ends (a SIGKILL included): a stale lock of a dead process is simply
taken over. The file holds the holder's pid, host, stage and start time, for the message a
second writer prints.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import socket
import time
from collections.abc import Iterator
from pathlib import Path

from doppel_data.errors import UsageError
from doppel_data.scene import MARKERS

POLL_S = 0.2


class Locked(UsageError):
    """Another process is writing the folder."""


def lock_path(folder: Path) -> Path:
    return folder / MARKERS / "lock"


def holder(folder: Path) -> str:
    """Who holds the lock, in words (as much as the file says)."""
    try:
        info = json.loads(lock_path(folder).read_text() or "{}")
    except (OSError, ValueError):
        info = {}
    since = time.strftime("%H:%M:%S", time.localtime(info["since"])) if "since" in info else "?"
    return (f"{info.get('stage', 'a stage')} (pid {info.get('pid', '?')} on "
            f"{info.get('host', '?')}, since {since})")  # fmt: skip


@contextlib.contextmanager
def hold(folder: Path, stage: str, *, wait: bool = False) -> Iterator[None]:
    """Hold ``folder``'s lock for the block; a second writer fails at once, or waits."""
    path = lock_path(folder)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        _acquire(fd, folder, wait)
        info = {"pid": os.getpid(), "host": socket.gethostname(), "stage": stage,
                "since": time.time()}  # fmt: skip
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps(info).encode(), 0)
        try:
            yield
        finally:
            os.ftruncate(fd, 0)
    finally:
        os.close(fd)  # closing drops the flock


def _acquire(fd: int, folder: Path, wait: bool) -> None:
    while True:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return
        except BlockingIOError:
            if not wait:
                raise Locked(f"{folder} is being written by {holder(folder)}; wait for it "
                             "to end, or pass --wait") from None  # fmt: skip
            time.sleep(POLL_S)
