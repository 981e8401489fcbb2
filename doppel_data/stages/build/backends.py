"""Where the units of a build run: in this process, a local process pool, or a Ray cluster.

All three run the same (scene, stage) units (:func:`.tasks.run_unit`) under one driver
(:func:`drive`): a scene's next unit is submitted when the one before it succeeded, and a
failed unit ends its scene. Politeness is one :class:`~doppel_data.web.http.Permits` for the
whole build: in this process, behind a multiprocessing manager for a pool, or in one Ray
actor for a cluster, so every worker obeys the same per-host limits and pauses.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from multiprocessing.managers import BaseManager
from pathlib import Path
from typing import Any, Protocol

from doppel_data.executors import SPAWN, process_pool, start_ray, watch_parent
from doppel_data.stages.build import tasks
from doppel_data.web.gates import LocalGate, Permits

log = logging.getLogger(__name__)
PERMITS_ACTOR = "doppel-data-permits"


class Backend(Protocol):
    def submit(self, row: dict, unit: str) -> Any: ...

    def wait(self, handles: list[Any]) -> list[tuple[Any, dict]]: ...

    def permits(self) -> dict[str, int]: ...


def drive(rows: list[dict], backend: Backend, on_result: Callable[[list[dict]], None]) -> None:
    """Every unit of every scene, in order per scene; ``on_result`` gets each scene's
    results once it is done or failed."""
    pending: dict[Any, tuple[dict, list[dict]]] = {}
    for row in rows:
        pending[backend.submit(row, tasks.scene_stages(row)[0])] = (row, [])
    while pending:
        for handle, result in backend.wait(list(pending)):
            row, results = pending.pop(handle)
            results.append(result)
            units = tasks.scene_stages(row)
            if result["status"] == "failed" or len(results) == len(units):
                on_result(results)
            else:
                pending[backend.submit(row, units[len(results)])] = (row, results)


class Inline:
    """One unit at a time in this process."""

    def __init__(self, settings: dict, scenes_dir: Path, max_downloads: int) -> None:
        self.settings, self.scenes_dir = settings, scenes_dir
        self.gate = LocalGate.for_threads(max_downloads)

    def submit(self, row: dict, unit: str) -> Future:
        fut: Future = Future()
        fut.set_result(tasks.run_unit(row, unit, self.settings, self.scenes_dir, self.gate))
        return fut

    def wait(self, handles: list[Future]) -> list[tuple[Future, dict]]:
        return [(h, h.result()) for h in handles]

    def permits(self) -> dict[str, int]:
        return self.gate.permits.stats()


class _Manager(BaseManager):
    """Serves one Permits to the processes of a local pool."""


_Manager.register("Permits", Permits)


class Pool:
    """``workers`` processes (spawned: pycolmap and threads don't survive fork). A worker
    that dies (a native crash) fails its unit, and a fresh pool takes the next ones."""

    def __init__(self, settings: dict, scenes_dir: Path, max_downloads: int, workers: int):
        self.settings, self.scenes_dir, self.workers = settings, scenes_dir, workers
        self.manager = _Manager(ctx=SPAWN)
        self.manager.start(watch_parent, (os.getpid(),))
        # Permits is registered on the manager class at import: mypy can't see it
        self.gate = LocalGate(self.manager.Permits(max_downloads))  # type: ignore[attr-defined]
        self.pool = self._new_pool()
        self.units: dict[Future, tuple[dict, str]] = {}

    def _new_pool(self) -> ProcessPoolExecutor:
        return process_pool(self.workers)

    def submit(self, row: dict, unit: str) -> Future:
        try:
            fut = self.pool.submit(
                tasks.run_unit, row, unit, self.settings, self.scenes_dir, self.gate
            )
        except BrokenProcessPool:
            self.pool = self._new_pool()
            return self.submit(row, unit)
        self.units[fut] = (row, unit)
        return fut

    def wait(self, handles: list[Future]) -> list[tuple[Future, dict]]:
        done, _ = wait(handles, return_when=FIRST_COMPLETED)
        return [(h, self._result(h)) for h in done]

    def _result(self, fut: Future) -> dict:
        row, unit = self.units.pop(fut)
        try:
            return fut.result()
        except BrokenProcessPool:
            log.error("%s: %s: a worker process died; see its log above", row["scene"], unit)
            error = "the worker process died (a crash in native code?); see the log"
            return {"scene": row["scene"], "stage": unit, "status": "failed", "error": error}

    def permits(self) -> dict[str, int]:
        return self.gate.permits.stats()

    def close(self, abort: bool = False) -> None:
        """Wait for the workers, or (``abort``: interrupted) end them, running units too
        (their writes are atomic, their markers unwritten: the next build redoes them)."""
        procs = list((getattr(self.pool, "_processes", None) or {}).values())
        self.pool.shutdown(wait=not abort, cancel_futures=True)
        if abort:
            for proc in procs:
                proc.terminate()
        self.manager.shutdown()


class _RayPermits:
    """The Permits interface over the cluster's actor."""

    def __init__(self, actor: Any) -> None:
        self.actor = actor

    def _call(self, method: str, *args: Any) -> Any:
        import ray

        return ray.get(getattr(self.actor, method).remote(*args))

    def acquire(self, kind: str, host: str, timeout: float) -> bool:
        return self._call("acquire", kind, host, timeout)

    def release(self, kind: str, host: str) -> None:
        self._call("release", kind, host)

    def pause(self, host: str, seconds: float) -> None:
        self._call("pause", host, seconds)

    def pause_left(self, host: str) -> float:
        return self._call("pause_left", host)

    def stats(self) -> dict[str, int]:
        return self._call("stats")


def ray_gate() -> LocalGate:
    """The gate of a Ray worker: the named actor of the cluster."""
    import ray

    return LocalGate(_RayPermits(ray.get_actor(PERMITS_ACTOR)))


def start_ray_permits(max_downloads: int) -> Any:
    """The cluster's one Permits actor (threaded, so that waiting callers don't block it)."""
    import ray

    actor_cls = ray.remote(num_cpus=0, max_concurrency=64)(Permits)
    return actor_cls.options(name=PERMITS_ACTOR, get_if_exists=True).remote(max_downloads)


def _ray_unit(row: dict, unit: str, settings: dict, scenes_dir: Path) -> dict:
    gate = ray_gate() if unit == "source" else None
    return tasks.run_unit(row, unit, settings, scenes_dir, gate, cluster=True)


class Ray:
    """Each unit a Ray task, with resource hints (mining: ``mine_cpus``, a GPU with CUDA)."""

    def __init__(
        self,
        settings: dict,
        scenes_dir: Path,
        max_downloads: int,
        address: str | None,
        mine_cpus: int,
    ) -> None:
        import pycolmap

        ray = start_ray(address)
        self.ray = ray
        self.settings, self.scenes_dir = settings, scenes_dir
        self.actor = start_ray_permits(max_downloads)
        self.task = ray.remote(_ray_unit)
        gpus = 1 if pycolmap.has_cuda else 0
        self.heavy = {"num_cpus": mine_cpus, "num_gpus": gpus}

    def submit(self, row: dict, unit: str) -> Any:
        opts = self.heavy if unit in ("mine-pairs", "flip") else {"num_cpus": 1}
        return self.task.options(**opts).remote(row, unit, self.settings, self.scenes_dir)

    def wait(self, handles: list[Any]) -> list[tuple[Any, dict]]:
        ready, _ = self.ray.wait(handles, num_returns=1)
        return [(h, self.ray.get(h)) for h in ready]

    def permits(self) -> dict[str, int]:
        return _RayPermits(self.actor).stats()

    def close(self, abort: bool = False) -> None:
        self.ray.kill(self.actor)
