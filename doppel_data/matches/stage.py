"""``doppel-data matches M --matcher loftr|colmap``: a match file for every pair of every set.

Matches go to a cache keyed by content (:mod:`.cache`): the sha1 of both images and the
matcher's fingerprint (LoFTR: its weights' sha1 and the frame; COLMAP: the scene database's
settings stamp). A pair already in the cache is never computed again, whichever manifest,
seed or row asks for it, and a killed run resumes where it stopped. The manifest folder gets
``matches_<matcher>.parquet``: each set's row index -> its cache file, which ``export
--matches`` links to the official ``loftr_matches/<set folder>/<idx>.npy``.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator
from pathlib import Path

import pandas as pd
import pyarrow as pa

from doppel_data.config import digest
from doppel_data.errors import UsageError
from doppel_data.manifest import SETS, read_manifest
from doppel_data.matches import cache, executors
from doppel_data.matches import colmap as colmap_matcher
from doppel_data.matches.config import MatchesConfig
from doppel_data.matches.frame import DIVISOR, LONG_EDGE
from doppel_data.parquet_io import write_table
from doppel_data.progress import progress_bar
from doppel_data.scene import parse_manifest_path

log = logging.getLogger(__name__)

INDEX = "matches_{matcher}.parquet"


def index_path(manifest_dir: Path, matcher: str) -> Path:
    return manifest_dir / INDEX.format(matcher=matcher)


def cache_dir(config: MatchesConfig) -> Path:
    return config.cache or (config.manifest_dir / "data" / "scenes").resolve() / ".matches"


def manifest_rows(manifest_dir: Path) -> pd.DataFrame:
    """Every row of every set present, with its set's row index (the official ``idx``)."""
    frames = []
    for s in SETS:
        if (manifest_dir / f"{s}.parquet").is_file():
            df = read_manifest(manifest_dir, s)
            frames.append(df.assign(set=s, row=range(len(df))))
    if not frames:
        raise UsageError(f"{manifest_dir}: no manifest parquet files; run doppel-data split "
                         f"--out {manifest_dir}")  # fmt: skip
    return pd.concat(frames, ignore_index=True)


def _files(manifest_dir: Path, path: str) -> tuple[Path, str]:
    """The scene folder of a manifest path and the image's name inside it."""
    root, scene, local = parse_manifest_path(path)
    return manifest_dir / "data" / root / scene, local


def work(config: MatchesConfig, todo: pd.DataFrame, store: Path,
         compute: Compute | None = None) -> int:  # fmt: skip
    """Compute and cache the matches of ``todo`` (a worker builds its own matcher)."""
    compute = compute or _matcher(config)[0]
    n = 0
    for keys, results in compute(todo):
        for k, r in zip(keys, results, strict=True):
            cache.write(cache.path(store, k), r["kpt0"], r["kpt1"], r["conf"])
        n += len(keys)
    return n


def run(config: MatchesConfig) -> Path:
    """Compute what the cache lacks, write the index; returns the index file."""
    rows = manifest_rows(config.manifest_dir)
    store = cache_dir(config)
    compute, fingerprint = _matcher(config)
    rows["key"] = [cache.key(a, b, fingerprint(pa_)) for a, b, pa_ in
                   zip(rows["sha1_a"], rows["sha1_b"], rows["path_a"], strict=True)]  # fmt: skip
    unique = rows.drop_duplicates("key")
    todo = unique[[not cache.path(store, k).is_file() for k in unique["key"]]]
    log.info("%s: %s pairs, %s distinct, %s to compute (the rest cached in %s)", config.matcher,
             f"{len(rows):,}", f"{len(unique):,}", f"{len(todo):,}", store)  # fmt: skip
    with progress_bar(f"matching ({config.matcher})", total=len(todo), unit="pairs") as advance:
        executors.compute(config, todo, store, advance, work, compute)
    index = rows[["set", "row", "pair_id", "key"]].assign(
        file=[str(cache.path(store, k)) for k in rows["key"]]
    )
    out = index_path(config.manifest_dir, config.matcher)
    write_table(pa.Table.from_pandas(index, preserve_index=False), out)
    return out


Compute = Callable[[pd.DataFrame], Iterator[tuple[list[str], list[dict]]]]


def _matcher(config: MatchesConfig) -> tuple[Compute, Callable[[str], str]]:
    """How to compute a batch of rows, and the fingerprint of the matcher for a row."""
    m = config.manifest_dir
    if config.matcher == "colmap":
        stamps: dict[Path, str] = {}

        def fp(path_a: str) -> str:
            db = _files(m, path_a)[0] / "colmap" / "database.db"
            if db not in stamps:
                stamps[db] = colmap_matcher.fingerprint(db)
            return stamps[db]

        def compute(todo: pd.DataFrame) -> Iterator[tuple[list[str], list[dict]]]:
            for k, a, b in zip(todo["key"], todo["path_a"], todo["path_b"], strict=True):
                (scene, name_a), (_, name_b) = _files(m, a), _files(m, b)
                yield [k], [colmap_matcher.match(scene / "colmap" / "database.db", scene,
                                                 name_a, name_b)]  # fmt: skip

        return compute, fp
    from doppel_data.matches.loftr import LoFTRMatcher

    model = LoFTRMatcher(config.weights, config.device)
    loftr_fp = digest({"matcher": "loftr", "weights": model.digest,
                       "frame": [LONG_EDGE, DIVISOR]})  # fmt: skip

    def compute_loftr(todo: pd.DataFrame) -> Iterator[tuple[list[str], list[dict]]]:
        for start in range(0, len(todo), config.batch):
            chunk = todo.iloc[start : start + config.batch]
            pairs = [(_image(m, a), _image(m, b)) for a, b in
                     zip(chunk["path_a"], chunk["path_b"], strict=True)]  # fmt: skip
            yield list(chunk["key"]), model.match(pairs)

    return compute_loftr, lambda _: loftr_fp


def _image(manifest_dir: Path, path: str) -> Path:
    scene, name = _files(manifest_dir, path)
    return scene / name
