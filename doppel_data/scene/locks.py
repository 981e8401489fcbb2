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
from doppel_data.scene.folder import MARKERS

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
    return (
        f"{info.get('stage', 'a stage')} (pid {info.get('pid', '?')} on "
        f"{info.get('host', '?')}, since {since})"
    )


@contextlib.contextmanager
def hold(folder: Path, stage: str, *, wait: bool = False) -> Iterator[None]:
    """Hold ``folder``'s lock for the block; a second writer fails at once, or waits. The
    lock file (and the folders made for it, when still empty) go when the block ends."""
    path = lock_path(folder)
    made = [d for d in (folder, path.parent) if not d.exists()]
    fd = _acquire(path, folder, wait)
    try:
        info = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "stage": stage,
            "since": time.time(),
        }
        os.pwrite(fd, json.dumps(info).encode(), 0)
        yield
    finally:
        path.unlink(missing_ok=True)  # before the unlock: a waiter re-checks the path
        os.close(fd)
        for d in reversed(made):
            with contextlib.suppress(OSError):
                d.rmdir()


def _acquire(path: Path, folder: Path, wait: bool) -> int:
    """An fd holding the flock of the file now at ``path`` (a waiter may have locked a file
    its holder unlinked on release: it tries again on the new one)."""
    while True:
        path.parent.mkdir(parents=True, exist_ok=True)  # a holder removes it when empty
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        except FileNotFoundError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            if not wait:
                raise Locked(
                    f"{folder} is being written by {holder(folder)}; wait for it "
                    "to end, or pass --wait"
                ) from None
            time.sleep(POLL_S)
            continue
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            os.ftruncate(fd, 0)
            return fd
        os.close(fd)
