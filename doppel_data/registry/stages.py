"""The table of stages: every command, the build and its backends read it.

Config classes and runners are named by import path and loaded when used, so that listing
the commands (``doppel-data --help``) imports no stage. What a stage's entry says decides its
lifecycle (:mod:`doppel_data.registry.lifecycle`): which folder it writes and locks, whether
that folder is built aside and swapped in, where its markers go.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from doppel_data.errors import UsageError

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
    # the config field naming the folder it writes, where that is not its target (matches,
    # remove and review write into a manifest or the scenes they are given)
    folder_option: str | None = None
    marks: bool = True  # it leaves a done marker in the folder it writes (review: none)
    # its folder is built in a staging folder beside it and swapped in whole, marker
    # included (export: a release is never seen half-written, the old one stays until then)
    staged: bool = False
    # each subfolder it writes (a scene) carries its own marker too, written as that part
    # finishes and kept by a rerun (megadepth; the runner gets a registry.Parts)
    marks_parts: bool = False
    # a config field whose value names the marker (matches: one marker per matcher)
    marker_by: str | None = None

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
        "geo-pairs",
        "scene",
        "geo_pairs.runner",
        "geo_pairs.config:GeoPairsConfig",
        "Pairs labelled by where the cameras stood (position, heading, field of view), "
        "matched with COLMAP.",
        inputs=("images", "review"),
        outputs=("database", "pairs", "geo_pairs", "suspicious"),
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
        marks_parts=True,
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
        folder_option="manifest_dir",
    ),
    _stage(
        "export",
        "dataset",
        "export.runner",
        "export.config:ExportConfig",
        "Export a manifest folder for others: Doppelgangers, Doppelgangers++ or Hugging "
        "Face layout, with credits, Croissant and SHA256SUMS.",
        target_help="Export folder to write.",
        staged=True,
    ),
    _stage(
        "matches",
        "dataset",
        "matches.runner",
        "matches.config:MatchesConfig",
        "A match file (LoFTR or COLMAP) for every pair of a manifest, cached by content.",
        folder_option="manifest_dir",
        marker_by="matcher",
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
        "evaluate",
        "dataset",
        "evaluate.runner",
        "evaluate.config:EvaluateConfig",
        "Score a model's predictions on a manifest's test set: AP and ROC AUC per scene and "
        "overall, bootstrap intervals, paired differences, beside the paper's table.",
        target_help="Folder to write the evaluation into.",
    ),
    _stage(
        "review",
        "dataset",
        "review.runner",
        "review.config:ReviewConfig",
        "Serve a local page to confirm or fix flagged images and doubtful pairs.",
        folder_option="scenes",
        marks=False,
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
# another pipeline, imported with a published database, or paired by the cameras' poses
PAIR_MAKERS = ("mine-pairs", "adopt", "megascenes", "geo-pairs")


def get(name: str) -> Stage:
    """A stage by name; an unknown name is an error, never a silent no-op."""
    try:
        return REGISTRY[name]
    except KeyError:
        raise UsageError(f"unknown stage {name!r}; stages: {', '.join(REGISTRY)}") from None
