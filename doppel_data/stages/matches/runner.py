"""``doppel-data matches M --matcher loftr|lightglue|colmap``: a match file for every pair.

Matches go to a cache keyed by content (:mod:`.cache`): the sha1 of both images and the
matcher's fingerprint (:mod:`doppel_data.publish.matcher_names`; LoFTR: its weights' sha1 and the
frame; LightGlue: its weights', the features' and, for SIFT, the scene database's settings
stamp; COLMAP: that stamp). A pair already in the cache is never computed again, whichever manifest,
seed or row asks for it, and a killed run resumes where it stopped. The manifest folder gets
``matches_<matcher>.parquet``: each set's row index -> its cache file, which ``export
--matches`` links to the official ``loftr_matches/<set folder>/<idx>.npy``.
"""

from __future__ import annotations

import logging
from pathlib import Path

import pandas as pd
import pyarrow as pa

from doppel_data import registry
from doppel_data.progress import progress_bar
from doppel_data.publish import matcher_names
from doppel_data.publish.manifest import read_sets, require_images
from doppel_data.scene.files import write_table
from doppel_data.stages.matches import cache, dispatch
from doppel_data.stages.matches.base import Matcher
from doppel_data.stages.matches.config import MatchesConfig

log = logging.getLogger(__name__)

INDEX = "matches_{matcher}.parquet"


def index_path(manifest_dir: Path, matcher: str) -> Path:
    return manifest_dir / INDEX.format(matcher=matcher)


def cache_dir(config: MatchesConfig) -> Path:
    return config.cache or (config.manifest_dir / "data" / "scenes").resolve() / ".matches"


def manifest_rows(manifest_dir: Path) -> pd.DataFrame:
    """Every row of every set present, with its set's row index (the official ``idx``)."""
    frames = [df.assign(set=s, row=range(len(df))) for s, df in read_sets(manifest_dir).items()]
    return pd.concat(frames, ignore_index=True)


def work(
    config: MatchesConfig, todo: pd.DataFrame, store: Path, matcher: Matcher | None = None
) -> int:
    """Compute and cache the matches of ``todo`` (a worker builds its own matcher)."""
    matcher = matcher or matcher_names.build(config)
    n = 0
    for start in range(0, len(todo), matcher.batch):
        chunk = todo.iloc[start : start + matcher.batch]
        for k, r in zip(chunk["key"], matcher.match(chunk), strict=True):
            cache.write(cache.path(store, k), r["kpt0"], r["kpt1"], r["conf"])
        n += len(chunk)
    return n


def run(config: MatchesConfig) -> registry.Made:
    """Compute what the cache lacks, write the index; returns the index file. The registry
    holds the manifest folder's lock for the run and marks the index (``matches-<matcher>``)."""
    rows = manifest_rows(config.manifest_dir)
    require_images(config.manifest_dir, dict(tuple(rows.groupby("set"))))  # before a model loads
    store = cache_dir(config)
    matcher: Matcher = matcher_names.build(config)
    rows["key"] = [
        cache.key(a, b, matcher.fingerprint(pa_))
        for a, b, pa_ in zip(rows["sha1_a"], rows["sha1_b"], rows["path_a"], strict=True)
    ]
    unique = rows.drop_duplicates("key")
    todo = unique[[not cache.path(store, k).is_file() for k in unique["key"]]]
    log.info(
        "%s: %s pairs, %s distinct, %s to compute (the rest cached in %s)",
        config.matcher,
        f"{len(rows):,}",
        f"{len(unique):,}",
        f"{len(todo):,}",
        store,
    )
    with progress_bar(f"matching ({config.matcher})", total=len(todo), unit="pairs") as advance:
        dispatch.compute(config, todo, store, advance, work, matcher)
    index = rows[["set", "row", "pair_id", "key"]].assign(
        file=[str(cache.path(store, k)) for k in rows["key"]]
    )
    out = index_path(config.manifest_dir, config.matcher)
    write_table(pa.Table.from_pandas(index, preserve_index=False), out)
    return registry.Made(out, {"pairs": len(rows), "computed": len(todo), "cache": str(store)})
