"""Where matches are computed: this process, one process per CUDA device, or Ray tasks
(the pools and Ray of :mod:`doppel_data.executors`, which the build uses too).

Every worker writes its pairs straight into the cache (atomic files, keyed by content), so
workers share nothing but the cache folder, and a task that dies leaves only pairs that the
next run computes.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, wait
from pathlib import Path
from typing import Any

import pandas as pd

from doppel_data.executors import process_pool, start_ray
from doppel_data.publish.matcher_names import MATCHERS
from doppel_data.stages.matches.config import MatchesConfig


def chunks(todo: pd.DataFrame, size: int) -> list[pd.DataFrame]:
    return [todo.iloc[i : i + size] for i in range(0, len(todo), size)]


def cuda_devices(config: MatchesConfig) -> list[str]:
    """The CUDA devices a torch matcher may use here ([] for the CPU or the COLMAP matcher)."""
    if not MATCHERS[config.matcher].torch or config.device == "cpu":
        return []
    try:
        import torch
    except ImportError:
        return []
    return [f"cuda:{i}" for i in range(torch.cuda.device_count())]


# computes and caches a chunk: (config, rows, cache folder, a built matcher or None) -> count.
# A module-level function, so that a spawned process or a Ray task can unpickle it.
Work = Callable[[MatchesConfig, pd.DataFrame, Path, Any], int]


def compute(
    config: MatchesConfig,
    todo: pd.DataFrame,
    store: Path,
    advance: Callable[[int], None],
    work: Work,
    inline: Any,
) -> None:
    """Compute ``todo`` with the configured executor, advancing the progress bar; ``inline``
    is the matcher this process built (workers elsewhere build their own)."""
    if not len(todo):
        return
    if config.executor == "ray":
        return _ray(config, todo, store, advance, work)
    devices = cuda_devices(config)
    if len(devices) <= 1:
        for chunk in chunks(todo, config.batch):
            advance(work(config, chunk, store, inline))
        return
    with process_pool(len(devices)) as pool:
        pending = {
            pool.submit(
                work,
                dataclasses.replace(config, device=devices[i % len(devices)]),
                chunk,
                store,
                None,
            )
            for i, chunk in enumerate(chunks(todo, config.chunk))
        }
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                advance(fut.result())


def _ray(
    config: MatchesConfig,
    todo: pd.DataFrame,
    store: Path,
    advance: Callable[[int], None],
    work: Work,
) -> None:
    ray = start_ray(config.address)
    gpus = 1 if MATCHERS[config.matcher].torch and config.device == "cuda" else 0
    task = ray.remote(work).options(num_cpus=1, num_gpus=gpus)
    pending = [task.remote(config, chunk, store, None) for chunk in chunks(todo, config.chunk)]
    while pending:
        ready, pending = ray.wait(pending, num_returns=1)
        advance(ray.get(ready[0]))
