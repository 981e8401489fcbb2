"""Where the scenes of a build run: a local process pool, or a Ray cluster.

Both keep Wikimedia's rules across all workers: one API request at a time and at most
``max_downloads`` downloads per host, and a Retry-After seen by any worker pauses all of them
(a manager-backed gate locally, one Ray actor on a cluster).
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing as mp
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

from doppel_data.build import tasks
from doppel_data.http import LocalGate

log = logging.getLogger(__name__)
POLL_S = 0.05


def shared_gate(manager: Any, max_downloads: int) -> LocalGate:
    """Permits shared by the processes of a local pool (multiprocessing manager objects)."""
    downloads = manager.BoundedSemaphore(max_downloads)
    return LocalGate(
        max_downloads, api_lock=manager.Lock(), downloads=downloads, pauses=manager.dict()
    )


def run_local(rows: list[dict], settings: dict, scenes_dir: Path, workers: int,
              on_result: Callable[[list[dict]], None]) -> None:  # fmt: skip
    max_downloads = settings.get("crawl", {}).get("downloads", 2)
    if workers <= 1:
        for row in rows:
            on_result(tasks.run_scene(row, settings, scenes_dir))
        return
    with mp.Manager() as manager:
        gate = shared_gate(manager, max_downloads)
        ctx = mp.get_context("spawn")  # pycolmap and threads: no fork
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            futures = [
                pool.submit(tasks.run_scene, row, settings, scenes_dir, gate) for row in rows
            ]
            for fut in as_completed(futures):
                on_result(fut.result())


# --- Ray --------------------------------------------------------------------------------
PERMITS_ACTOR = "doppel-data-permits"


def _permits_class():
    import ray

    @ray.remote(num_cpus=0)
    class Permits:
        """One per cluster: the politeness permits of every Wikimedia host."""

        def __init__(self, max_downloads: int) -> None:
            self.max_downloads = max_downloads
            self.api: dict[str, bool] = {}
            self.downloads: dict[str, int] = {}
            self.pauses: dict[str, float] = {}
            self.peak = {"api": 0, "downloads": 0}

        def acquire(self, kind: str, host: str) -> bool:
            if kind == "api":
                if self.api.get(host):
                    return False
                self.api[host] = True
                self.peak["api"] = max(self.peak["api"], 1)
                return True
            if self.downloads.get(host, 0) >= self.max_downloads:
                return False
            self.downloads[host] = self.downloads.get(host, 0) + 1
            self.peak["downloads"] = max(self.peak["downloads"], self.downloads[host])
            return True

        def release(self, kind: str, host: str) -> None:
            if kind == "api":
                self.api[host] = False
            else:
                self.downloads[host] -= 1

        def pause(self, host: str, seconds: float) -> None:
            self.pauses[host] = max(self.pauses.get(host, 0.0), time.time() + seconds)

        def pause_left(self, host: str) -> float:
            return self.pauses.get(host, 0.0) - time.time()

        def stats(self) -> dict:
            return dict(self.peak)

    return Permits


class RayGate:
    """The gate interface of doppel_data.http, backed by the cluster's Permits actor."""

    def __init__(self) -> None:
        import ray

        self._ray = ray
        self._actor = ray.get_actor(PERMITS_ACTOR)

    @contextlib.contextmanager
    def _permit(self, kind: str, host: str) -> Iterator[None]:
        while not self._ray.get(self._actor.acquire.remote(kind, host)):
            time.sleep(POLL_S)
        try:
            yield
        finally:
            self._ray.get(self._actor.release.remote(kind, host))

    def api(self, host: str):
        return self._permit("api", host)

    def download(self, host: str):
        return self._permit("download", host)

    def pause(self, host: str, seconds: float) -> None:
        self._ray.get(self._actor.pause.remote(host, seconds))

    def pause_left(self, host: str) -> float:
        return self._ray.get(self._actor.pause_left.remote(host))


def _ray_stage(
    row: dict, stage: str, settings: dict, scenes_dir: Path, upstream: dict | None
) -> dict:
    if upstream is not None and upstream["status"] == "failed":
        return {"scene": row["scene"], "stage": stage, "status": "failed",
                "error": f"not run: {upstream['stage']} failed", "params": ""}  # fmt: skip
    gate = RayGate() if stage == "source" else None
    return tasks.run_scene_stage(row, stage, settings, scenes_dir,
                                 upstream["params"] if upstream else "", gate)  # fmt: skip


def run_ray(rows: list[dict], settings: dict, scenes_dir: Path, address: str | None,
            mine_cpus: int, on_result: Callable[[list[dict]], None]) -> dict:  # fmt: skip
    """Each (scene, stage) is a Ray task, chained by its inputs; returns the permits' peaks."""
    import pycolmap
    import ray

    if not ray.is_initialized():
        ray.init(address=address, log_to_driver=False)
    max_downloads = settings.get("crawl", {}).get("downloads", 2)
    permits = _permits_class().options(name=PERMITS_ACTOR, get_if_exists=True).remote(max_downloads)
    stage_task = ray.remote(_ray_stage)
    gpus = 1 if pycolmap.has_cuda else 0
    finals = {}
    chains: dict[str, list] = {}
    for row in rows:
        prev = None
        chain = []
        for stage in tasks.stage_configs(row, settings):
            opts = (
                {"num_cpus": mine_cpus, "num_gpus": gpus}
                if stage in ("mine", "flip")
                else {"num_cpus": 1}
            )
            prev = stage_task.options(**opts).remote(row, stage, settings, scenes_dir, prev)
            chain.append(prev)
        chains[row["scene"]] = chain
        finals[prev] = row["scene"]
    pending = list(finals)
    while pending:
        ready, pending = ray.wait(pending, num_returns=1)
        scene = finals[ready[0]]
        results = ray.get(chains[scene])
        cut = next((k for k, r in enumerate(results) if r["status"] == "failed"), len(results) - 1)
        on_result(results[: cut + 1])
    stats = ray.get(permits.stats.remote())
    ray.kill(permits)
    return stats
