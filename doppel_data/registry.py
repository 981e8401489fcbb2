"""The stage registry: every command, the build and its backends read it.

A stage is a module with a config dataclass and ``run(config, target) -> Path``. What the
target is depends on the stage's kind:

- ``source``: ``run(config, out_dir)`` makes the scene ``out_dir/<scene>`` (crawl,
  import-folder, synth) and returns it;
- ``scene``: ``run(config, scene)`` works on one scene folder (mine-pairs, filter, flip);
- ``dataset``: ``run(config, out)`` works on a folder of scenes or a manifest (megadepth,
  split, validate, export, report, build, discover, check-landmarks).

Config classes and runners are named by import path and loaded when used, so that listing
the commands (``doppel-data --help``) imports no stage. Stage modules never import each
other; every caller runs them through :func:`call`, and each finishes through
:func:`complete`.
"""

from __future__ import annotations

import contextlib
import importlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from doppel_data.config import check, fingerprint
from doppel_data.errors import UsageError
from doppel_data.scene import locks, markers, paths
from doppel_data.scene.folder import Scene

Kind = Literal["source", "scene", "dataset"]


@dataclass(frozen=True, kw_only=True)
class Stage:
    """One stage: its command name, config class, runner, and the scene files it hands on."""

    name: str
    kind: Kind
    config: str  # "module:Class"
    runner: str  # "module:function"
    help: str
    inputs: tuple[str, ...] = ()  # Scene attributes it reads (hashed into its marker)
    outputs: tuple[str, ...] = ()  # Scene attributes it writes (each file has one writer)
    target_help: str = ""  # the CLI help of its target (--out or the scene folder)
    writes_folder: bool = True  # its target is a folder it writes (and locks while it runs)
    several: bool = False  # a scene stage the CLI runs on several scene folders in turn

    def config_class(self) -> type:
        cls: type = _load(self.config)
        return cls

    def load(self) -> Callable[..., Path]:
        runner: Callable[..., Path] = _load(self.runner)
        return runner


def _load(path: str) -> Any:
    module, _, attr = path.partition(":")
    return getattr(importlib.import_module(module), attr)


def _stage(name: str, kind: Kind, module: str, config: str, help: str, **kw: Any) -> Stage:
    return Stage(
        name=name,
        kind=kind,
        config=f"doppel_data.stages.{config}",
        runner=f"doppel_data.stages.{module}:run",
        help=help,
        **kw,
    )


SCENE_FOLDER = "A scene folder with images.parquet."
STAGES: tuple[Stage, ...] = (
    _stage(
        "crawl",
        "source",
        "crawl.runner",
        "crawl.config:CrawlConfig",
        "Walk a Commons category tree, label images by direction and download them.",
        outputs=("images_dir", "images", "categories", "state_dir"),
        target_help="Dataset folder; scenes go in OUT/<scene>.",
    ),
    _stage(
        "import-folder",
        "source",
        "sources.import_folder",
        "sources.config:ImportConfig",
        "Make a scene from a folder tree ROOT/<direction>/**/*.jpg.",
        outputs=("images_dir", "images"),
        target_help="Dataset folder; scenes go in OUT/<scene>.",
    ),
    _stage(
        "synth",
        "source",
        "sources.synth",
        "sources.config:SynthConfig",
        "Render a synthetic doppelganger scene with known labels.",
        outputs=("images_dir", "images"),
        target_help="Dataset folder; scenes go in OUT/<scene>.",
    ),
    _stage(
        "megascenes",
        "source",
        "megascenes.runner",
        "megascenes.config:MegaScenesConfig",
        "Import a MegaScenes scene: labelled photos and the verified pairs of its database.",
        inputs=("images", "pairs", "review"),
        outputs=(
            "images_dir",
            "images",
            "categories",
            "megascenes_database",
            "megascenes_names",
            "pairs",
            "state_dir",
        ),
        target_help="Dataset folder; scenes go in OUT/<scene>.",
    ),
    _stage(
        "mine-pairs",
        "scene",
        "mine_pairs.runner",
        "mine_pairs.config:MineConfig",
        "Match a scene's images with COLMAP, label pairs, flag mislabeled images.",
        inputs=("images", "review"),
        outputs=("database", "pairs", "suspicious"),
        target_help=SCENE_FOLDER,
    ),
    _stage(
        "filter",
        "scene",
        "mine_pairs.filter",
        "mine_pairs.config:FilterConfig",
        "Run the mislabel filter again on a mined scene.",
        inputs=("images", "pairs", "review"),
        outputs=("suspicious",),
        target_help=SCENE_FOLDER,
    ),
    _stage(
        "adopt",
        "scene",
        "mine_pairs.adopt",
        "mine_pairs.config:AdoptConfig",
        "Take in pairs matched elsewhere (images.parquet, pairs.parquet) for split.",
        inputs=("images", "pairs", "review"),
        outputs=("suspicious",),
        target_help=SCENE_FOLDER,
    ),
    _stage(
        "flip",
        "scene",
        "flip.runner",
        "flip.config:FlipConfig",
        "Mirror one side of sampled positive pairs into training negatives.",
        inputs=("images", "pairs", "suspicious"),
        outputs=("flip_images", "flip_pairs"),
        target_help="Mined scene folders.",
        several=True,
    ),
    _stage(
        "megadepth",
        "dataset",
        "megadepth.runner",
        "megadepth.config:MegaDepthConfig",
        "MegaDepth positives by co-visibility overlap and their mirrored negatives.",
        target_help="Folder for MegaDepth scene pairs.",
    ),
    _stage(
        "split",
        "dataset",
        "split.runner",
        "split.config:SplitConfig",
        "Write train and test manifests from mined scenes, refusing leakage.",
        target_help="Manifest folder to write.",
    ),
    _stage(
        "validate",
        "dataset",
        "validate.runner",
        "validate.config:ValidateConfig",
        "Check a manifest folder's invariants, or an export's sums and credits; exit 1 "
        "on any problem.",
        writes_folder=False,
    ),
    _stage(
        "hydrate",
        "dataset",
        "hydrate.runner",
        "hydrate.config:HydrateConfig",
        "Rebuild an ids release: every photo at its recorded version, checked, as a "
        "manifest folder; what is missing is reported.",
        target_help="Manifest folder to write.",
    ),
    _stage(
        "remove",
        "dataset",
        "remove.runner",
        "remove.config:RemoveConfig",
        "Take photos out of a manifest folder with every pair that uses them (a takedown).",
        writes_folder=False,
    ),
    _stage(
        "export",
        "dataset",
        "export.runner",
        "export.config:ExportConfig",
        "Export a manifest folder for others: Doppelgangers, Doppelgangers++ or Hugging "
        "Face layout, with credits, Croissant and SHA256SUMS.",
        target_help="Export folder to write.",
    ),
    _stage(
        "matches",
        "dataset",
        "matches.runner",
        "matches.config:MatchesConfig",
        "A match file (LoFTR or COLMAP) for every pair of a manifest, cached by content.",
        writes_folder=False,
    ),
    _stage(
        "report",
        "dataset",
        "report.runner",
        "report.config:ReportConfig",
        "Tables, baselines, plots and sheets of pairs of a manifest folder.",
        target_help="Report folder to write.",
    ),
    _stage(
        "review",
        "dataset",
        "review.runner",
        "review.config:ReviewConfig",
        "Serve a local page to confirm or fix flagged images and doubtful pairs.",
        writes_folder=False,
    ),
    _stage(
        "compare-paper",
        "dataset",
        "report.compare",
        "report.config:CompareConfig",
        "One line per figure of a manifest further from the paper's than its tolerance.",
        writes_folder=False,
    ),
    _stage(
        "build",
        "dataset",
        "build.runner",
        "build.config:BuildConfig",
        "Crawl or make, mine, flip every scene of a landmark list, then split and report.",
        target_help="Build folder (scenes, manifest, report).",
    ),
    _stage(
        "discover",
        "dataset",
        "discover.runner",
        "discover.config:DiscoverConfig",
        "Find landmark categories with direction subcategories (seeds and search).",
        target_help="CSV of candidate landmarks to write.",
        writes_folder=False,
    ),
    Stage(
        name="check-landmarks",
        kind="dataset",
        config="doppel_data.stages.discover.config:CheckConfig",
        runner="doppel_data.stages.discover.runner:check",
        help="Say for each row of a landmark list whether its category exists and has sides.",
        writes_folder=False,
    ),
)
REGISTRY: dict[str, Stage] = {s.name: s for s in STAGES}
# the stages whose marker says a scene's pairs.parquet is done: matched here, adopted from
# another pipeline, or imported with a published database
PAIR_MAKERS = ("mine-pairs", "adopt", "megascenes")


def get(name: str) -> Stage:
    """A stage by name; an unknown name is an error, never a silent no-op."""
    try:
        return REGISTRY[name]
    except KeyError:
        raise UsageError(f"unknown stage {name!r}; stages: {', '.join(REGISTRY)}") from None


def inputs_of(name: str, scene: Scene) -> dict[str, Path]:
    return {attr: scene.path(attr) for attr in get(name).inputs}


def complete(
    name: str,
    config: Any,
    target: Scene | Path,
    summary: dict[str, Any] | None = None,
    *,
    settings: str | None = None,
    inputs: dict[str, Path] | None = None,
) -> Path:
    """How every stage finishes: its done marker, written last, with its settings and the
    inputs it read (by default the fingerprint of ``config`` and the registry's inputs)."""
    scene = Scene.of(target)
    return markers.write(
        scene.root,
        name,
        settings=fingerprint(config) if settings is None else settings,
        inputs=inputs_of(name, scene) if inputs is None else inputs,
        summary=summary,
    )


def up_to_date(name: str, config: Any, scene: Scene) -> bool:
    """Done with these settings on the very input files it would read now."""
    return markers.is_current(
        scene.root, name, settings=fingerprint(config), inputs=inputs_of(name, scene)
    )


def source_folder(config: Any, out_dir: Path) -> Path:
    """Where a source stage makes its scene: ``out_dir/<scene>``, the name checked here."""
    return out_dir / paths.scene_name(config.scene_name())


def written_folder(stage: Stage, config: Any, target: Any) -> Path | None:
    """The folder a run writes (and locks): the scene, or the stage's output folder; none
    for a dry run, which writes nothing."""
    if getattr(config, "dry_run", False):
        return None
    if stage.kind == "source":
        return source_folder(config, target)
    if stage.kind == "scene":
        return Scene.of(target).root
    return target if stage.writes_folder and target is not None else None


def call(
    name: str,
    config: Any,
    target: Any = None,
    *,
    wait: bool = False,
    nested: bool = False,
    **extra: Any,
) -> Path:
    """Run a stage as every caller must: options checked, its folder locked, its old marker
    dropped first (so that a run killed half-way leaves no marker that says done). A stage
    that runs another on the folder it holds passes ``nested`` (the lock is its own)."""
    stage = get(name)
    check(config)
    folder = written_folder(stage, config, target)
    hold: contextlib.AbstractContextManager[None] = contextlib.nullcontext()
    if folder is not None and not nested:
        hold = locks.hold(folder, name, wait=wait)
    with hold:
        if folder is not None and stage.kind != "dataset":
            markers.clear(folder, name)
        args = () if target is None else (target,)
        return stage.load()(config, *args, **extra)


def require_pairs(scene: Scene, made_by: tuple[str, ...] = PAIR_MAKERS) -> str:
    """Refuse a scene whose pairs no finished stage of ``made_by`` made; the name of the
    one that did (the first whose marker is there)."""
    made = next((m for m in made_by if markers.read(scene.root, m)), made_by[0])
    require(made, scene)
    return made


def require(name: str, scene: Scene, *, hint: str | None = None) -> None:
    """Refuse a scene whose ``name`` stage did not finish, or finished on other inputs."""
    data = markers.read(scene.root, name)
    todo = hint or f"run doppel-data {name} {scene.root}"
    if data is None:
        raise UsageError(f"{scene.root}: {name} did not finish here (no done marker); {todo}")
    if data.get("inputs") != markers.hash_inputs(inputs_of(name, scene)):
        raise UsageError(f"{scene.root}: {name} is older than the files it read; {todo}")
