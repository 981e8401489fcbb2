"""``doppel-data``: each command maps flags onto a stage's config dataclass and nothing else.

Commands come from the stage registry (:mod:`doppel_data.registry`): the flags from the config
class (light modules), the runner imported only when the command runs, so ``--help`` never
pays for pycolmap, matplotlib or Ray.
"""

from __future__ import annotations

import dataclasses
import inspect
import logging
import sys
from pathlib import Path
from typing import Annotated, Any, get_type_hints

import typer

from doppel_data import registry
from doppel_data.config import make
from doppel_data.errors import DoppelError
from doppel_data.scene.folder import Scene
from doppel_data.version import __version__

app = typer.Typer(
    add_completion=False,
    rich_markup_mode=None,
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


def _target(stage: registry.Stage) -> dict[str, tuple[type, Any]]:
    """The command's own path parameter: --out, a scene folder, or none."""
    if stage.several:
        arg = typer.Argument(help=stage.target_help, metavar="SCENE_DIR...")
        return {"scene_dirs": (list[Path], arg)}
    if stage.kind == "scene":
        arg = typer.Argument(help=stage.target_help, metavar="SCENE_DIR")
        return {"scene_dir": (Path, arg)}
    if stage.target_help:
        return {"out_dir": (Path, typer.Option("--out", help=stage.target_help))}
    return {}


def _invoke(stage: registry.Stage, config: Any, paths: dict[str, Any], wait: bool) -> Path | None:
    if "scene_dirs" in paths:  # a stage that takes several scene folders (flip)
        runs = [registry.call(stage.name, config, Scene(p), wait=wait) for p in paths["scene_dirs"]]
        return runs[-1]
    if stage.kind == "scene":
        return registry.call(stage.name, config, Scene(paths["scene_dir"]), wait=wait)
    return registry.call(stage.name, config, *paths.values(), wait=wait)


def _params(config_cls: type) -> list[inspect.Parameter]:
    hints = get_type_hints(config_cls)
    params = []
    for f in dataclasses.fields(config_cls):
        meta = f.metadata
        default = inspect.Parameter.empty if f.default is dataclasses.MISSING else f.default
        if f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        if meta.get("argument"):
            info = typer.Argument(help=meta["help"], show_default=False, metavar=f.name.upper())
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
    return params


def stage_command(stage: registry.Stage) -> None:
    """Register one stage: config fields become flags, its target an option or argument."""
    config_cls = stage.config_class()
    params = _params(config_cls)
    target = _target(stage)
    for pname, (ptype, info) in target.items():
        params.append(
            inspect.Parameter(
                pname, inspect.Parameter.KEYWORD_ONLY, annotation=Annotated[ptype, info]
            )
        )
    if (
        stage.kind != "dataset"
        or stage.folder_option
        or (stage.writes_folder and stage.target_help)
    ):
        wait = typer.Option("--wait", help="If another process writes the folder, wait for it.")
        params.append(
            inspect.Parameter(
                "wait",
                inspect.Parameter.KEYWORD_ONLY,
                default=False,
                annotation=Annotated[bool, wait],
            )
        )
    verbose = typer.Option("--verbose", "-v", help="Debug logging.")
    params.append(
        inspect.Parameter(
            "verbose",
            inspect.Parameter.KEYWORD_ONLY,
            default=False,
            annotation=Annotated[bool, verbose],
        )
    )
    config_names = {f.name for f in dataclasses.fields(config_cls)}

    def command(**kwargs: Any) -> None:
        _setup_logging(kwargs.pop("verbose"))
        wait = kwargs.pop("wait", False)
        paths = {k: v for k, v in kwargs.items() if k not in config_names}
        try:
            config: Any = make(config_cls, {k: v for k, v in kwargs.items() if k in config_names})
            out = _invoke(stage, config, paths, wait)
        except DoppelError as e:
            typer.echo(f"doppel-data {stage.name}: error: {e}", err=True)
            raise typer.Exit(e.exit_code) from None
        except KeyboardInterrupt:
            typer.echo(f"doppel-data {stage.name}: interrupted; run it again to resume", err=True)
            raise typer.Exit(130) from None
        if out is not None:  # a stage whose output is what it printed returns None
            typer.echo(str(out))

    command.__signature__ = inspect.Signature(params)  # type: ignore[attr-defined]
    command.__doc__ = stage.help
    app.command(stage.name)(command)


for _stage in registry.STAGES:
    stage_command(_stage)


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
