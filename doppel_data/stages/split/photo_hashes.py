"""The leakage check's dHashes, made while the scenes are still being read.

Reading the scenes holds the GIL much of the time and leaves part of the machine idle; a
photo's hash needs only its file. So each scene's photos, once its rows are known, go to
worker processes (the cache's photos do not), and the check collects the hashes at the end.
Hashes are made per file, so whichever path of a photo the check asks for, it is there.
"""

from __future__ import annotations

import logging
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from doppel_data.errors import UsageError
from doppel_data.executors import process_pool
from doppel_data.images import hash_cache
from doppel_data.images.hash_cache import HashCache
from doppel_data.images.hashes import dhash_chunk
from doppel_data.progress import progress_bar
from doppel_data.scene.folder import parse_manifest_path

log = logging.getLogger(__name__)

CHUNK = 128  # files a worker hashes at a time
IN_PROCESS = 512  # fewer photos than this to hash: in this process (a worker takes ~0.5 s)


@dataclass(frozen=True)
class Photos:
    """Distinct photos: each one's sha1 and the manifest path it first has."""

    sha1: list[str]
    path: list[str]


def distinct(tables: list[pa.Table]) -> Photos:
    """Each distinct photo of manifest rows (by sha1) with the first path it has there."""
    tables = [t for t in tables if len(t)]
    if not tables:
        return Photos([], [])
    pairs = pa.concat_tables(tables) if len(tables) > 1 else tables[0]
    sha1 = pa.chunked_array(pairs["sha1_a"].chunks + pairs["sha1_b"].chunks, pa.string())
    # one dictionary over every chunk, its codes numbered in order of first appearance: a row
    # is a first one when its code exceeds every code before it
    codes = pc.dictionary_encode(sha1, null_encoding="encode").chunks
    index = np.concatenate([c.indices.to_numpy(zero_copy_only=False) for c in codes])
    index = index.astype(np.int64)
    before = np.maximum.accumulate(np.concatenate([[-1], index[:-1]]))
    first = np.flatnonzero(index > before)
    # taken from each side's own columns: a take over the two sides' chunks joined copies
    # every path first
    n = len(pairs)
    a, b = pa.array(first[first < n]), pa.array(first[first >= n] - n)
    return Photos(
        pairs["sha1_a"].take(a).to_pylist() + pairs["sha1_b"].take(b).to_pylist(),
        pairs["path_a"].take(a).to_pylist() + pairs["path_b"].take(b).to_pylist(),
    )


def files_of(paths: list[str], roots: dict[str, Path | None]) -> list[str]:
    """Each manifest path's file. The first path of each scene is checked in full
    (:func:`parse_manifest_path`), the rest for the parts that could leave the scene."""
    bases = {name: str(root) for name, root in roots.items() if root is not None}
    seen: set[tuple[str, str]] = set()
    out = []
    for path in paths:
        parts = path.split("/")
        if len(parts) < 3 or (parts[0], parts[1]) not in seen or not _plain(parts[2:], path):
            root, scene, _ = parse_manifest_path(path)  # a bad one raises
            seen.add((root, scene))
        out.append(f"{bases[parts[0]]}/{path[len(parts[0]) + 1 :]}")
    return out


def _plain(parts: list[str], path: str) -> bool:
    return "\\" not in path and not any(p in ("", ".", "..") for p in parts)


class PhotoHashes:
    """The dHash of every photo handed to :meth:`add`, from the cache or made in
    ``workers`` processes (started once ``IN_PROCESS`` photos the cache lacks are waiting;
    fewer are hashed here, at the end)."""

    def __init__(self, roots: dict[str, Path | None], cache: Path | None, workers: int) -> None:
        self.roots, self.workers = roots, workers
        self.cache = HashCache(cache)
        self.known: dict[str, int] = {}  # manifest path -> dHash
        self.keys: dict[str, str] = {}  # manifest path -> cache key
        self.cached: set[str] = set()  # the paths the cache had
        self.waiting: list[tuple[str, str]] = []  # (path, file) the cache lacks, not yet sent
        self.jobs: list[tuple[list[str], Future[list[int | ValueError]]]] = []
        self.pool: ProcessPoolExecutor | None = None

    def __enter__(self) -> PhotoHashes:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        if self.pool is not None:  # a refusal (or any error) leaves no worker behind
            self.pool.shutdown(wait=kind is None, cancel_futures=True)

    def add(self, tables: list[pa.Table]) -> None:
        """The photos of a scene's rows: looked up now, the rest hashed in the background."""
        self._add(distinct(tables))

    def _add(self, photos: Photos) -> None:
        pairs = zip(photos.sha1, photos.path, strict=True)
        new = [(s, p) for s, p in pairs if p not in self.keys]
        if not new:
            return
        paths = [p for _, p in new]
        files = files_of(paths, self.roots)
        try:
            keys = hash_cache.keys([s for s, _ in new], files)
        except OSError as e:
            raise UsageError(
                f"{e.filename}: can't be read for the leakage check ({e.strerror})"
            ) from None
        hashes, known = self.cache.lookup(keys)
        self.keys.update(zip(paths, keys, strict=True))
        for k in np.flatnonzero(known).tolist():
            self.known[paths[k]] = int(hashes[k])
            self.cached.add(paths[k])
        self.waiting += [(paths[k], files[k]) for k in np.flatnonzero(~known).tolist()]
        if len(self.waiting) >= IN_PROCESS:
            self._submit()

    def _submit(self) -> None:
        """The photos waiting, to the workers (started now if they were not)."""
        if self.pool is None:
            self.pool = process_pool(max(1, self.workers))
        for start in range(0, len(self.waiting), CHUNK):
            block = self.waiting[start : start + CHUNK]
            job = self.pool.submit(dhash_chunk, [file for _, file in block])
            self.jobs.append(([path for path, _ in block], job))
        self.waiting = []

    def of(self, photos: Photos) -> np.ndarray:
        """The dHash of each photo (its path's), in order; a file that does not decode is
        refused by name. What was made goes into the cache."""
        self._add(photos)  # any path not seen while reading (a photo's first path elsewhere)
        if self.waiting and self.pool is not None:
            self._submit()
        elif self.waiting:  # too few to start processes for
            block, self.waiting = self.waiting, []
            done: Future[list[int | ValueError]] = Future()
            done.set_result(dhash_chunk([file for _, file in block]))
            self.jobs.append(([path for path, _ in block], done))
        self._collect(set(photos.path))
        cached = sum(p in self.cached for p in photos.path)
        log.info("dHash of %s images: %s from the cache", f"{len(photos.path):,}", f"{cached:,}")
        return np.array([self.known[p] for p in photos.path], np.uint64)

    def _collect(self, wanted: set[str]) -> None:
        made_keys, made = [], []
        total = sum(len(paths) for paths, _ in self.jobs)
        with progress_bar("hashing images", total=total) as advance:
            for paths, job in self.jobs:
                for path, value in zip(paths, job.result(), strict=True):
                    if isinstance(value, ValueError):
                        if path in wanted:
                            self._refuse(path, value)
                        continue
                    self.known[path] = value
                    made_keys.append(self.keys[path])
                    made.append(value)
                advance(len(paths))
        self.jobs = []
        if made:
            self.cache.add(made_keys, np.array(made, np.uint64))
            self.cache.save()

    def _refuse(self, path: str, value: ValueError) -> None:
        root, scene, _ = parse_manifest_path(path)
        file = files_of([path], self.roots)[0]
        raise UsageError(
            f"{file}: can't be decoded for the leakage check ({value}); "
            f"fix or remove it and mine {self.roots[root]}/{scene} again"
        )
