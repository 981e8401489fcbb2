"""``doppel-data``: each command maps flags onto a stage's config dataclass and nothing else."""

from __future__ import annotations

import dataclasses
import inspect
import logging
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, get_type_hints

import typer

from doppel_data import __version__, crawl, discover, export, validate
from doppel_data.build import stage as build
from doppel_data.errors import DoppelError
from doppel_data.flip import stage as flip
from doppel_data.megadepth import stage as megadepth
from doppel_data.mine import knn
from doppel_data.mine import stage as mine
from doppel_data.report import stage as report
from doppel_data.sources import import_folder, synth
from doppel_data.split import stage as split

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="Build Doppelgangers-style image pair datasets from Wikimedia Commons and MegaDepth.",
    pretty_exceptions_enable=False,
)


def _setup_logging(verbose: bool) -> None:
    from rich.console import Console
    from rich.logging import RichHandler

    # logs and progress on stderr; stdout carries only the command's output path
    handler = RichHandler(
        console=Console(stderr=True), show_path=False, show_time=False, markup=False
    )
    handler.setFormatter(logging.Formatter("%(message)s"))
    logging.basicConfig(level=logging.DEBUG if verbose else logging.INFO, handlers=[handler])


def stage_command(
    name: str,
    config_cls: type,
    runner: Callable[..., Path],
    paths: dict[str, tuple[type, Any]],
    help: str,
) -> None:
    """Register ``name``: config fields become flags, ``paths`` become extra options."""
    hints = get_type_hints(config_cls)
    params = []
    for f in dataclasses.fields(config_cls):
        meta = f.metadata
        default = inspect.Parameter.empty if f.default is dataclasses.MISSING else f.default
        if f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        if meta.get("argument"):
            info = typer.Argument(help=meta["help"], show_default=False)
        else:
            decls = [meta["flag"]] if meta.get("flag") else []
            info = typer.Option(*decls, help=meta["help"], envvar=meta.get("envvar"))
        params.append(
            inspect.Parameter(
                f.name,
                inspect.Parameter.KEYWORD_ONLY,
                default=default,
                annotation=Annotated[hints[f.name], info],
            )
        )
    for pname, (ptype, info) in paths.items():
        params.append(
            inspect.Parameter(
                pname, inspect.Parameter.KEYWORD_ONLY, annotation=Annotated[ptype, info]
            )
        )
    params.append(
        inspect.Parameter(
            "verbose",
            inspect.Parameter.KEYWORD_ONLY,
            default=False,
            annotation=Annotated[bool, typer.Option("--verbose", "-v", help="Debug logging.")],
        )
    )
    config_names = {f.name for f in dataclasses.fields(config_cls)}

    def command(**kwargs: Any) -> None:
        _setup_logging(kwargs.pop("verbose"))
        config = config_cls(**{k: v for k, v in kwargs.items() if k in config_names})
        path_args = {k: v for k, v in kwargs.items() if k not in config_names}
        try:
            out = runner(config, **path_args)
        except DoppelError as e:
            typer.echo(f"doppel-data {name}: error: {e}", err=True)
            raise typer.Exit(e.exit_code) from None
        except KeyboardInterrupt:
            typer.echo(f"doppel-data {name}: interrupted; run it again to resume", err=True)
            raise typer.Exit(130) from None
        typer.echo(str(out))

    command.__signature__ = inspect.Signature(params)  # type: ignore[attr-defined]
    command.__doc__ = help
    app.command(name)(command)


OUT = {"out_dir": (Path, typer.Option("--out", help="Dataset folder; scenes go in OUT/<scene>."))}
SCENE = {"scene_dir": (Path, typer.Argument(help="A scene folder with images.parquet."))}
stage_command(
    "crawl",
    crawl.CrawlConfig,
    crawl.run,
    OUT,
    help="Walk a Commons category tree, label images by direction and download them.",
)
stage_command(
    "mine-pairs",
    mine.MineConfig,
    mine.run,
    SCENE,
    help="Match a scene's images with COLMAP, label pairs, flag mislabeled images.",
)
stage_command(
    "filter",
    knn.FilterConfig,
    knn.run,
    SCENE,
    help="Run the KNN mislabel filter again on a mined scene.",
)
stage_command(
    "import-folder",
    import_folder.ImportConfig,
    import_folder.run,
    OUT,
    help="Make a scene from a folder tree ROOT/<direction>/**/*.jpg.",
)
stage_command(
    "synth",
    synth.SynthConfig,
    synth.run,
    OUT,
    help="Render a synthetic doppelganger scene with known labels.",
)

stage_command(
    "flip",
    flip.FlipConfig,
    flip.run,
    {"scene_dirs": (list[Path], typer.Argument(help="Mined scene folders."))},
    help="Mirror one side of sampled positive pairs into training negatives.",
)
stage_command(
    "megadepth",
    megadepth.MegaDepthConfig,
    megadepth.run,
    {"out_dir": (Path, typer.Option("--out", help="Folder for MegaDepth scene pairs."))},
    help="MegaDepth positives by co-visibility overlap and their mirrored negatives.",
)
stage_command(
    "split",
    split.SplitConfig,
    split.run,
    {"out_dir": (Path, typer.Option("--out", help="Manifest folder to write."))},
    help="Write train and test manifests from mined scenes, refusing leakage.",
)
stage_command(
    "validate",
    validate.ValidateConfig,
    validate.run,
    {},
    help="Check a manifest folder's schema and invariants; exit 1 on any problem.",
)
stage_command(
    "export",
    export.ExportConfig,
    export.run,
    {"out_dir": (Path, typer.Option("--out", help="Export folder to write."))},
    help="Export a manifest folder in the official Doppelgangers layout.",
)

stage_command(
    "report",
    report.ReportConfig,
    report.run,
    {"out_dir": (Path, typer.Option("--out", help="Report folder to write."))},
    help="Tables, baselines, plots and sheets of pairs of a manifest folder.",
)

stage_command(
    "build",
    build.BuildConfig,
    build.run,
    {"out_dir": (Path, typer.Option("--out", help="Build folder (scenes, manifest, report)."))},
    help="Crawl or make, mine, flip every scene of a landmark list, then split and report.",
)

stage_command(
    "discover",
    discover.DiscoverConfig,
    discover.run,
    {"out": (Path, typer.Option("--out", help="CSV of candidate landmarks to write."))},
    help="Find landmark categories with direction subcategories (seeds and search).",
)
stage_command(
    "check-landmarks",
    discover.CheckConfig,
    discover.check,
    {},
    help="Say for each row of a landmark list whether its category exists and has sides.",
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"doppel-data {__version__}")
        raise typer.Exit()


@app.callback()
def main(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Show the version.")
    ] = False,
) -> None:
    """Build Doppelgangers-style image pair datasets."""


if __name__ == "__main__":
    sys.exit(app())
