"""The (scene, stage) units of a build: what each runs, and one result rule for every backend.

A scene's stages are ``source`` (crawl, megascenes, import-folder or synth), ``mine-pairs``
(with the mislabel filter; not for a MegaScenes scene, which comes with its pairs) and, for
training scenes, ``flip``. A unit is skipped when its stage's marker
is current (:func:`doppel_data.registry.up_to_date`: same settings, same input files), so a
changed option or a re-mined scene redoes exactly what depends on it.
"""

from __future__ import annotations

import dataclasses
import logging
import time
import traceback
from pathlib import Path
from typing import Any

from doppel_data import registry
from doppel_data.colmap.options import ColmapConfig
from doppel_data.config import make, options, toml_label
from doppel_data.errors import DoppelError, UsageError
from doppel_data.labels.landmarks import position
from doppel_data.scene.files import read_columns
from doppel_data.scene.folder import Scene

log = logging.getLogger(__name__)

# the build's TOML sections, each a stage's name but [colmap], which feeds every stage that
# fills a COLMAP database
SECTIONS = (
    "colmap",
    "crawl",
    "megascenes",
    "synth",
    "mine-pairs",
    "geo-pairs",
    "flip",
    "megadepth",
    "split",
    "report",
    "matches",
)
SHARD_ABOVE = 500  # photos above which a scene's mining is sharded on a Ray cluster
RENAMED = {"mine": "mine-pairs"}  # old section names, still read
COLMAP_FIELDS = tuple(f.name for f in dataclasses.fields(ColmapConfig))
COLMAP_USERS = ("mine-pairs", "geo-pairs", "flip", "megadepth")
# what mine-pairs fills a database with when [colmap] is silent: a build's flip says so too
# (flip alone would read the database's stamp, and its marker then keys other settings)
COLMAP_DEFAULTS = {
    f.name: f.default for f in dataclasses.fields(ColmapConfig) if f.name != "device"
}


def section_class(section: str) -> type:
    return ColmapConfig if section == "colmap" else registry.get(section).config_class()


def section_options(section: str, values: dict[str, Any]) -> dict[str, Any]:
    """A TOML section's options checked as the stage's config checks them (names, types,
    bounds), as one line naming the section and option; converted (paths, tuples)."""
    return options(section_class(section), values, toml_label(section))


def build_config(name: str, opts: dict[str, Any]) -> Any:
    """A stage's config from a build's options, by the one constructor (config.make)."""
    return make(registry.get(name).config_class(), opts, toml_label(name))


def colmap_settings(settings: dict[str, dict]) -> dict[str, Any]:
    """The COLMAP settings of every scene: [colmap], which [mine-pairs] may also set."""
    mine = settings.get("mine-pairs", {})
    out = {**settings.get("colmap", {}), **{k: v for k, v in mine.items() if k in COLMAP_FIELDS}}
    for section in ("geo-pairs", "flip", "megadepth"):
        extra = sorted(set(settings.get(section, {})) & set(COLMAP_FIELDS))
        if extra:
            raise UsageError(
                f"--config [{section}] {extra[0]}: COLMAP settings go in [colmap], "
                "so that mining and mirrors are verified alike"
            )
    return out


def stage_options(section: str, settings: dict[str, dict]) -> dict[str, Any]:
    opts = dict(settings.get(section, {}))
    if section == "flip":
        opts.update(COLMAP_DEFAULTS)
    if section in COLMAP_USERS:
        opts.update(colmap_settings(settings))
    return opts


def source_stage(row: dict, settings: dict[str, dict]) -> tuple[str, Any]:
    """What makes the scene: a Commons crawl, a MegaScenes import, a local folder, or a
    synth scene."""
    category, scene, where = row["category"], row["scene"], position(row)
    if row.get("source") == "megascenes":
        ref = row.get("megascenes_id") or category
        opts = {**settings.get("megascenes", {}), "scene_ref": ref, "scene": scene, **where}
        return "megascenes", build_config("megascenes", opts)
    if category.startswith("synth:"):
        opts = {**settings.get("synth", {}), "scene": scene, "seed": int(category[6:]), **where}
        return "synth", build_config("synth", opts)
    if category.startswith("folder:"):
        opts = {"root": category[7:], "scene": scene, **where}
        if row.get("poses"):
            opts["poses"] = row["poses"]
        return "import-folder", build_config("import-folder", opts)
    opts = {**settings.get("crawl", {}), "category": category, "scene": scene, **where}
    return "crawl", build_config("crawl", opts)


def scene_stages(row: dict) -> list[str]:
    """The build's names for a scene's units, in order; a MegaScenes scene comes with its
    pairs (no mine-pairs); a posed folder is geo-paired."""
    if row["split"] == "megadepth":  # a MegaScenes scene's models: one unit, into OUT/megadepth
        return ["megadepth"]
    units = ["source", "mine-pairs", "flip"]
    if row.get("source") == "megascenes":
        units.remove("mine-pairs")
    if row.get("poses"):  # a posed folder: pairs from where the cameras stood
        units[1] = "geo-pairs"
    return units if row["split"] == "train" else units[:-1]


def unit_stage(row: dict, unit: str, settings: dict[str, dict]) -> tuple[str, Any]:
    """The registry stage and config of one unit."""
    if unit == "source":
        return source_stage(row, settings)
    opts = stage_options(unit, settings)
    if unit == "megadepth":
        opts.update(megascenes=row.get("megascenes_id") or row["category"], scene=row["scene"])
    return unit, build_config(unit, opts)


def asking(rows: list[dict], settings: dict[str, dict], scenes_dir: Path) -> list[Any]:
    """The configs of the units still to run that ask a host (their ``hosts()``): what the
    build checks to answer before any work (a finished scene asks nothing again)."""
    found = []
    for row in rows:
        for unit in scene_stages(row):
            name, config = unit_stage(row, unit, settings)
            if not getattr(config, "hosts", lambda: ())():
                continue
            base = megadepth_dir(scenes_dir) if unit == "megadepth" else scenes_dir
            if not registry.up_to_date(name, config, Scene(base / row["scene"])):
                found.append(config)
    return found


def megadepth_dir(scenes_dir: Path) -> Path:
    """``OUT/megadepth``, beside ``OUT/scenes``: every MegaDepth-style scene of a build."""
    return scenes_dir.parent / "megadepth"


def shard_large(name: str, config: Any, scene: Scene) -> Any:
    """On a Ray cluster, mine-pairs of a scene of more than :data:`SHARD_ABOVE` photos
    spreads the scene itself over the cluster (``--executor ray``: shards of images and of
    pairs), so that the largest scene does not bound the build; a smaller one stays one
    task. The marker is the same either way (the executor is not a setting of the result)."""
    if name != "mine-pairs" or not scene.images.is_file():
        return config
    photos = read_columns(scene.images, ["status"])
    if int((photos["status"] == "ok").sum()) <= SHARD_ABOVE:
        return config
    return dataclasses.replace(config, executor="ray", address=None)


def run_unit(
    row: dict,
    unit: str,
    settings: dict[str, dict],
    scenes_dir: Path,
    gate: Any = None,
    cluster: bool = False,
) -> dict:
    """One stage of one scene. Never raises: the result says ok, skipped or failed (with the
    error and, if unexpected, its traceback), so one scene's failure stops only that scene.
    ``cluster``: the unit runs on a Ray cluster, where a large scene's mining is sharded."""
    scene = Scene(scenes_dir / row["scene"])
    if unit == "megadepth":
        scene = Scene(megadepth_dir(scenes_dir) / row["scene"])
    result = {"scene": row["scene"], "stage": unit}
    try:
        name, config = unit_stage(row, unit, settings)
        if cluster:
            config = shard_large(name, config, scene)
        if registry.up_to_date(name, config, scene):
            return {**result, "status": "skipped"}
        t = time.perf_counter()
        log.info("%s: %s ...", row["scene"], unit)
        if registry.get(name).kind == "source":
            extra = {"gate": gate} if name == "crawl" else {}
            registry.call(name, config, scenes_dir, probe=False, **extra)
        elif unit == "megadepth":
            registry.call(name, config, scene.root.parent, probe=False)
        else:
            registry.call(name, config, scene)
    except DoppelError as e:
        return {**result, "status": "failed", "error": str(e), "exit_code": e.exit_code}
    except Exception as e:  # a scene's bug must not stop the others; it is reported in full
        log.exception("%s: %s failed unexpectedly", row["scene"], unit)
        return {
            **result,
            "status": "failed",
            "error": f"{type(e).__name__}: {e}",
            "exit_code": 1,
            "traceback": traceback.format_exc(),
        }
    return {**result, "status": "ok", "seconds": round(time.perf_counter() - t, 2)}
