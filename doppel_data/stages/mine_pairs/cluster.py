"""``mine-pairs --executor ray``: one scene's extraction and matching spread over a Ray
cluster, in shards (:mod:`doppel_data.colmap.shards`), so that the largest scene uses the
whole cluster rather than one task of it.

Extraction runs in shards of images, matching and verification in shards of candidate pairs,
each a Ray task of :data:`TASK_CPUS` CPU; retrieval (above ``--exhaustive-max``) runs once,
here, on the merged features. Each phase has at least :data:`MIN_SHARDS` shards, whatever
the scene's size, so that it spreads over nodes of one CPU each. The shards are cut the same
way on every run (images in name order, pairs in the candidates file's order) and keyed by
the settings and what they hold: a rerun after this process was killed merges the shards
that finished and runs only the others. A worker killed mid-shard leaves no finished shard;
Ray runs the task again (:data:`RETRIES`).

The scene folder must be on storage every node sees at the same path (as for ``build
--executor ray``): the workers read the images and the database there and write their shards
beside it.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from doppel_data.colmap import options, shards
from doppel_data.colmap.database import Database
from doppel_data.colmap.features import read_pair_file
from doppel_data.config import digest
from doppel_data.executors import start_ray
from doppel_data.progress import progress_bar
from doppel_data.scene.folder import Scene
from doppel_data.stages.mine_pairs.config import MineConfig

log = logging.getLogger(__name__)

MIN_SHARDS = 4  # shards a phase has at least, however small the scene
SHARD_IMAGES = 64  # images an extraction shard holds at most
SHARD_PAIRS = 4096  # candidate pairs a matching shard holds at most
TASK_CPUS = 1  # CPUs (and pycolmap threads) a shard's task asks for
RETRIES = 3  # runs of a shard whose worker died, after the first
READ_CHUNK = 100_000  # candidate pairs read at a time


def cut(items: list[Any], most: int) -> list[list[Any]]:
    """``items`` in order, in at least :data:`MIN_SHARDS` shards (fewer only when there are
    fewer items) of at most ``most`` each, as even as can be."""
    if not items:
        return []
    n = min(len(items), max(MIN_SHARDS, math.ceil(len(items) / most)))
    size = math.ceil(len(items) / n)
    return [items[i : i + size] for i in range(0, len(items), size)]


def _key(config: MineConfig, phase: str, items: list[Any]) -> str:
    fingerprint = options.settings_fingerprint(options.database_settings(config))
    return digest({"phase": phase, "database": fingerprint, "items": digest(items)})[:20]


def extract(config: MineConfig, scene: Scene, names: list[str]) -> set[str]:
    """Every name extracted into the scene's database, by shards on the cluster; returns the
    names that have features (as :func:`doppel_data.colmap.features.extract_missing`)."""
    have = Database(scene.database).extracted()
    folder = scene.colmap_dir / "shards"
    plan = [(shard, _key(config, "extract", shard)) for shard in cut(sorted(names), SHARD_IMAGES)]
    todo = [(s, k) for s, k in plan if not set(s) <= have]
    log.info(
        "extracting %d images in %d shards on the cluster (%d shards done before)",
        sum(len(s) for s, _ in todo),
        len(todo),
        len(plan) - len(todo),
    )

    def submit(ray: Any, shard: list[str], key: str) -> Any:
        task = ray.remote(shards.extract_shard).options(
            num_cpus=TASK_CPUS, max_retries=RETRIES, retry_exceptions=False
        )
        return task.remote(config, str(scene.root), shard, str(folder), key, TASK_CPUS)

    done = _run(config, folder, "extract", todo, submit, "extracting SIFT")
    # merged in name order, whatever order they finished in: COLMAP numbers the images in
    # merge order, and a pair is matched and verified in the order of its two ids
    place = {shards.shard_paths(folder, "extract", k)[0]: i for i, (_, k) in enumerate(plan)}
    done.sort(key=lambda path: place[path])
    if done:
        shards.merge_extracted(scene.database, done, folder)
        _drop(done)
    _tidy(folder, "extract")
    return Database(scene.database).extracted()


def match(config: MineConfig, scene: Scene, candidates: Path) -> int:
    """Every candidate pair of the file matched and verified into the scene's database, by
    shards on the cluster, each merged as it finishes; returns the number of pairs asked
    for (as :func:`doppel_data.colmap.features.match_missing`)."""
    from doppel_data.colmap.features import pairs_done

    pairs = [p for chunk in read_pair_file(candidates, READ_CHUNK) for p in chunk]
    folder = scene.colmap_dir / "shards"
    plan = [(shard, _key(config, "match", shard)) for shard in cut(pairs, SHARD_PAIRS)]
    done_before = pairs_done(scene.database)
    todo = [(s, k) for s, k in plan if not all(done_before(s))]
    log.info(
        "matching %s candidate pairs in %d shards on the cluster (%d shards done before)",
        f"{sum(len(s) for s, _ in todo):,}",
        len(todo),
        len(plan) - len(todo),
    )
    db = str(scene.database)

    def submit(ray: Any, shard: list[tuple[str, str]], key: str) -> Any:
        task = ray.remote(shards.match_shard).options(
            num_cpus=TASK_CPUS, max_retries=RETRIES, retry_exceptions=False
        )
        return task.remote(config, db, shard, str(folder), key, TASK_CPUS)

    def merge(path: Path) -> None:
        shards.merge_matches(scene.database, path)
        _drop([path])

    _run(config, folder, "match", todo, submit, "matching pairs", on_done=merge)
    _tidy(folder, "match")
    return len(pairs)


def _run(
    config: MineConfig,
    folder: Path,
    phase: str,
    todo: list[tuple[list[Any], str]],
    submit: Callable[[Any, list[Any], str], Any],
    title: str,
    on_done: Callable[[Path], None] | None = None,
) -> list[Path]:
    """The shards of ``todo`` that finished before, then the others run on the cluster;
    each finished shard's database handed to ``on_done`` as it comes (or all returned)."""
    found: list[Path] = []
    waiting: dict[Any, list[Any]] = {}
    ray: Any = None
    with progress_bar(title, total=sum(len(s) for s, _ in todo)) as advance:
        for shard, key in todo:
            ready = shards.finished(folder, phase, key)
            if ready is not None:  # finished by a run that was killed before merging it
                found.append(ready)
                advance(len(shard))
                continue
            ray = ray or start_ray(config.address)
            waiting[submit(ray, shard, key)] = shard
        if on_done is not None:
            for path in found:
                on_done(path)
            found = []
        ran, kept = len(waiting), len(todo) - len(waiting)
        while waiting:
            ready_refs, _ = ray.wait(list(waiting), num_returns=1)
            ref = ready_refs[0]
            path = Path(ray.get(ref))
            advance(len(waiting.pop(ref)))
            if on_done is not None:
                on_done(path)
            else:
                found.append(path)
    log.info("%s: %d shards run on the cluster, %d finished by an earlier run", phase, ran, kept)
    return found


def _tidy(folder: Path, phase: str) -> None:
    """Once every shard of a phase is merged: what killed workers left (their temporary
    databases, their notes) goes, and the folder when it is empty."""
    if not folder.is_dir():
        return
    for left in [*folder.glob(f".{phase}-*"), *folder.glob(f"{phase}-*.started")]:
        left.unlink(missing_ok=True)
    if not any(folder.iterdir()):
        folder.rmdir()


def _drop(paths: list[Path]) -> None:
    """Merged shards: their databases and markers go."""
    for path in paths:
        for leftover in (path, *(Path(f"{path}{s}") for s in ("-wal", "-shm", "-journal"))):
            leftover.unlink(missing_ok=True)
        path.with_suffix(".json").unlink(missing_ok=True)
