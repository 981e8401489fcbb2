"""The per-scene stages of a build, with done markers, runnable by any executor.

Each stage of each scene writes ``<scene>/.build/<stage>.json`` last, recording a fingerprint
of its parameters and of the stage before it: a rerun skips a stage whose marker matches,
and redoes it (and what follows) when its parameters changed.
"""

from __future__ import annotations

import json
import logging
import time
import traceback
from dataclasses import asdict
from pathlib import Path
from typing import Any

from doppel_data import crawl
from doppel_data.config import fingerprint
from doppel_data.errors import DoppelError
from doppel_data.flip import stage as flip
from doppel_data.mine import stage as mine
from doppel_data.parquet_io import write_json
from doppel_data.sources import import_folder, synth

log = logging.getLogger(__name__)

SCENE_STAGES = ("source", "mine", "flip")


def source_config(row: dict, settings: dict[str, dict]) -> tuple[str, Any]:
    """What makes the scene: a Commons crawl, a local folder, or a synth scene."""
    category, scene = row["category"], row["scene"]
    if category.startswith("synth:"):
        cfg = {**settings.get("synth", {}), "scene": scene, "seed": int(category[6:])}
        return "synth", synth.SynthConfig(**cfg)
    if category.startswith("folder:"):
        return "folder", import_folder.ImportConfig(root=Path(category[7:]), scene=scene)
    cfg = {**settings.get("crawl", {}), "category": category, "scene": scene}
    return "crawl", crawl.CrawlConfig(**cfg)


def stage_configs(row: dict, settings: dict[str, dict]) -> dict[str, tuple[str, Any]]:
    out = {"source": source_config(row, settings),
           "mine": ("mine", mine.MineConfig(**settings.get("mine", {})))}  # fmt: skip
    if row["split"] == "train":  # mirrored negatives are for training only
        out["flip"] = ("flip", flip.FlipConfig(**settings.get("flip", {})))
    return out


def _marker(scene_dir: Path, stage: str) -> Path:
    return scene_dir / ".build" / f"{stage}.json"


def _done(scene_dir: Path, stage: str, params: str) -> bool:
    try:
        return json.loads(_marker(scene_dir, stage).read_text())["params"] == params
    except (OSError, ValueError, KeyError):
        return False


def run_stage(kind: str, config: Any, scene_dir: Path, gate: Any = None) -> None:
    scenes_dir = scene_dir.parent
    if kind == "crawl":
        crawl.run(config, scenes_dir, gate=gate)
    elif kind == "synth":
        synth.run(config, scenes_dir)
    elif kind == "folder":
        import_folder.run(config, scenes_dir)
    elif kind == "mine":
        mine.run(config, scene_dir)
    elif kind == "flip":
        flip.run_scene(config, scene_dir)


def run_scene_stage(
    row: dict,
    stage: str,
    settings: dict[str, dict],
    scenes_dir: Path,
    upstream: str,
    gate: Any = None,
) -> dict:
    """One stage of one scene: skipped when done with these parameters. Never raises: the
    result says ok, skipped or failed (with the error and, if unexpected, its traceback)."""
    scene_dir = scenes_dir / row["scene"]
    kind, config = stage_configs(row, settings)[stage]
    params = fingerprint(config) + ":" + upstream
    result = {"scene": row["scene"], "stage": stage, "params": params}
    if _done(scene_dir, stage, params):
        return {**result, "status": "skipped"}
    t = time.perf_counter()
    log.info("%s: %s ...", row["scene"], stage)
    try:
        run_stage(kind, config, scene_dir, gate)
    except DoppelError as e:
        return {**result, "status": "failed", "error": str(e)}
    except Exception as e:  # a scene's bug must not stop the others; it is reported in full
        log.exception("%s: %s failed unexpectedly", row["scene"], stage)
        return {**result, "status": "failed", "error": f"{type(e).__name__}: {e}",
                "traceback": traceback.format_exc()}  # fmt: skip
    seconds = round(time.perf_counter() - t, 2)
    marker = {"params": params, "config": asdict(config), "seconds": seconds}
    write_json(_marker(scene_dir, stage), marker)
    return {**result, "status": "ok"}


def run_scene(
    row: dict, settings: dict[str, dict], scenes_dir: Path, gate: Any = None
) -> list[dict]:
    """Every stage of a scene in order; a failed stage stops that scene only."""
    results, upstream = [], ""
    for stage in stage_configs(row, settings):
        res = run_scene_stage(row, stage, settings, scenes_dir, upstream, gate)
        results.append(res)
        if res["status"] == "failed":
            break
        upstream = res["params"]
    return results
