"""Photos' dHashes kept between runs, by content: a second split of the same scenes into a
new manifest folder decodes nothing (docs/benchmarks.md measures it).

The key is the photo's sha1 as ``images.parquet`` records it (for a Commons photo, the
original's, which a local thumbnail shares with no other file), with the file's own size
and modification time (:func:`keys`): a file changed behind the scene's back
(re-encoded, truncated, replaced) is another key and is decoded again, while a scene copied
with its times (``cp -p``, ``rsync -t``) still hits. The file's name carries the hash
function's version (:data:`VERSION`): a changed function starts a new file and never mixes
with the old hashes. The cache lives outside any
dataset (``$XDG_CACHE_HOME/doppel-data``), where split may write without touching the scenes
it reads; losing it costs time, never a verdict. Two runs writing it at once each write a
whole file (the later one's wins); an unreadable file is read as empty.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from doppel_data.scene.files import write_table

log = logging.getLogger(__name__)

VERSION = 1  # of :func:`doppel_data.images.hashes.dhash`: bump it when the function changes


def default_folder() -> Path:
    """``$XDG_CACHE_HOME/doppel-data`` (``~/.cache/doppel-data`` without it)."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "doppel-data"


def keys(sha1: list[str], files: list[str]) -> list[str]:
    """Each photo's key: ``sha1:size:mtime_ns`` of its file (OSError: a file not there)."""
    out = []
    for digest, file in zip(sha1, files, strict=True):
        st = os.stat(file)
        out.append(f"{digest}:{st.st_size}:{st.st_mtime_ns}")
    return out


class HashCache:
    """The dHashes of photos by :func:`keys`, read once and written back with what was
    added."""

    def __init__(self, folder: Path | None) -> None:
        self.path = folder / f"dhash-v{VERSION}.parquet" if folder is not None else None
        self.keys, self.dhash = self._read()
        self.new: list[tuple[pa.Array, np.ndarray]] = []

    def _read(self) -> tuple[pa.Array, np.ndarray]:
        empty = (pa.array([], pa.string()), np.zeros(0, np.uint64))
        if self.path is None or not self.path.is_file():
            return empty
        try:
            table = pq.read_table(self.path, columns=["key", "dhash"])
            keys = table["key"].combine_chunks().cast(pa.string())
            dhash = table["dhash"].to_numpy().astype(np.uint64)
        except (pa.ArrowException, OSError, ValueError, KeyError) as e:
            log.warning("%s: unreadable (%s); hashing as if empty", self.path, e)
            return empty
        return keys, dhash

    def lookup(self, keys: list[str]) -> tuple[np.ndarray, np.ndarray]:
        """The hashes of the photos of these keys (0 where unknown) and a mask of those
        known."""
        at = pc.index_in(pa.array(keys, pa.string()), value_set=self.keys)
        known = at.is_valid().to_numpy(zero_copy_only=False)
        if not len(self.dhash):
            return np.zeros(len(keys), np.uint64), known
        hashes = self.dhash[pc.fill_null(at, 0).to_numpy(zero_copy_only=False)]
        return np.where(known, hashes, np.uint64(0)), known

    def add(self, keys: list[str], dhash: np.ndarray) -> None:
        """Hashes made in this run, written by :meth:`save`."""
        if keys:
            self.new.append((pa.array(keys, pa.string()), dhash.astype(np.uint64)))

    def save(self) -> None:
        """The old hashes and the new ones in one file, atomically; a cache that cannot be
        written (a read-only home) is said in one line and the run goes on."""
        if self.path is None or not self.new:
            return
        keys = pa.concat_arrays([self.keys, *(k for k, _ in self.new)])
        dhash = np.concatenate([self.dhash, *(d for _, d in self.new)])
        try:
            write_table(pa.table({"key": keys, "dhash": dhash}), self.path)
        except OSError as e:
            log.warning(
                "dHash cache %s not written (%s): the next split hashes again", self.path, e
            )
            return
        added = len(keys) - len(self.keys)
        log.info(
            "dHash cache: %s photos added, %s in %s", f"{added:,}", f"{len(keys):,}", self.path
        )
