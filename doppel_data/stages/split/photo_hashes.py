"""The photos of the written sets and their dHashes, for the leakage check.

A photo is known by its sha1 and the first manifest path it has; its hash is the one its
scene's writer kept in images.parquet (``dhash``), else its file's, from the content-keyed
cache (:mod:`doppel_data.images.hash_cache`) or made in worker processes: opening a JPEG is
Python and holds the GIL, so threads gained nothing.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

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
IN_PROCESS = 512  # fewer photos than this to hash: in this process (a worker starts in ~0.5 s)


@dataclass(frozen=True)
class Photos:
    """Distinct photos: each one's sha1 and the manifest path it first has."""

    sha1: list[str]
    path: list[str]


def distinct(pairs: pa.Table) -> Photos:
    """Each distinct photo of manifest rows (by sha1) with the first path it has there."""
    if not len(pairs):
        return Photos([], [])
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


HEX = "^[0-9a-f]{16}$"
NONE = pa.schema([("path", pa.string()), ("dhash", pa.string())])


def written(images: pa.Table, folder: Path, prefix: str) -> pa.Table:
    """The dHash each photo's writer kept in images.parquet, by the manifest path the photo
    has (``prefix``: root/scene/), for the photos whose file in ``folder`` (the scene) still
    has the size the writer wrote (``local_bytes``): a split of scenes made since decodes
    none of them, and a photo rewritten or broken since is hashed (or refused) as before.
    A value that is not 16 hex digits is not trusted either."""
    if not _described(images):
        return NONE.empty_table()
    kept = images.filter(pc.match_substring_regex(images["dhash"], HEX))
    kept = kept.filter(pc.and_(pc.is_valid(kept["local_bytes"]), pc.is_valid(kept["local_path"])))
    local, sizes = kept["local_path"].to_pylist(), kept["local_bytes"].to_pylist()
    same = [_size(folder / rel) == n for rel, n in zip(local, sizes, strict=True)]
    kept = kept.filter(pa.array(same, pa.bool_()))
    path = pc.binary_join_element_wise(prefix, kept["local_path"], "")
    return pa.table({"path": path, "dhash": kept["dhash"]}, schema=NONE)


def _described(images: pa.Table) -> bool:
    """Whether the table has string ``dhash`` and ``local_path`` and integer ``local_bytes``
    columns (a scene made before them has neither of the two)."""
    names, kinds = images.column_names, (pa.types.is_string, pa.types.is_integer)
    wanted = {"dhash": kinds[0], "local_path": kinds[0], "local_bytes": kinds[1]}
    return all(c in names and is_kind(images[c].type) for c, is_kind in wanted.items())


def _size(path: Path) -> int | None:
    try:
        return path.stat().st_size
    except OSError:
        return None  # hashed from the file, which names the problem


def phashes(
    photos: Photos,
    roots: dict[str, Path | None],
    cache: HashCache,
    workers: int,
    known: pa.Table | None = None,
) -> np.ndarray:
    """The dHash of each photo (its path's file), in order: as its scene wrote it
    (``known``, :func:`written`), else from the cache where it has the photo as it is now,
    else made, in ``workers`` processes when there are ``IN_PROCESS`` or more to make; the
    cache keeps what was made. A file that does not decode is refused by name."""
    files = files_of(photos.path, roots)  # every path checked, whether its file is read or not
    hashes, have = _known(photos.path, known)
    rest = np.flatnonzero(~have)
    cached = 0
    if len(rest):
        sub = Photos([photos.sha1[i] for i in rest], [photos.path[i] for i in rest])
        hashes[rest], cached = _of_files(sub, [files[i] for i in rest], roots, cache, workers)
    log.info(
        "dHash of %s images: %s as their scenes wrote them, %s from the cache",
        f"{len(photos.path):,}",
        f"{int(have.sum()):,}",
        f"{cached:,}",
    )
    return hashes


def _known(paths: list[str], known: pa.Table | None) -> tuple[np.ndarray, np.ndarray]:
    """The hashes ``known`` has of ``paths`` (uint64), and which it has."""
    hashes = np.zeros(len(paths), np.uint64)
    if known is None or not len(known) or not paths:
        return hashes, np.zeros(len(paths), bool)
    at = pc.index_in(pa.array(paths, pa.string()), value_set=known["path"])
    have = pc.is_valid(at).to_numpy(zero_copy_only=False)
    values = known["dhash"].take(at.filter(pc.is_valid(at))).to_pylist()
    hashes[have] = np.array([int(v, 16) for v in values], np.uint64)
    return hashes, have


def _of_files(
    photos: Photos,
    files: list[str],
    roots: dict[str, Path | None],
    cache: HashCache,
    workers: int,
) -> tuple[np.ndarray, int]:
    """The dHash of each photo's file (``files``, :func:`files_of` its paths), from the cache
    or made; and how many the cache had."""
    try:
        keys = hash_cache.keys(photos.sha1, files)
    except OSError as e:
        raise UsageError(
            f"{e.filename}: can't be read for the leakage check ({e.strerror})"
        ) from None
    hashes, known = cache.lookup(keys)
    todo = np.flatnonzero(~known)
    made = _hash([files[i] for i in todo], workers)
    for i, value in zip(todo.tolist(), made, strict=True):
        if isinstance(value, ValueError):
            root, scene, _ = parse_manifest_path(photos.path[i])
            raise UsageError(
                f"{files[i]}: can't be decoded for the leakage check ({value}); "
                f"fix or remove it and mine {roots[root]}/{scene} again"
            )
    if len(todo):
        hashes[todo] = np.array(made, np.uint64)
        cache.add([keys[i] for i in todo], hashes[todo])
        cache.save()
    return hashes, int(known.sum())


def _hash(files: list[str], workers: int) -> list[int | ValueError]:
    """:func:`dhash_chunk` of the files, ``CHUNK`` at a time on worker processes; here when
    they are few. Made after the scenes are read, not while: workers beside the reading
    threads slowed both (a cold split took 12.1-12.9 s that way, 10.1-10.7 s this way)."""
    if workers <= 1 or len(files) < IN_PROCESS:
        return dhash_chunk(files)
    out: list[int | ValueError] = []
    with progress_bar("hashing images", total=len(files)) as advance, process_pool(workers) as pool:
        blocks = [files[k : k + CHUNK] for k in range(0, len(files), CHUNK)]
        for block, values in zip(blocks, pool.map(dhash_chunk, blocks), strict=True):
            out += values
            advance(len(block))
    return out
