"""How every stage runs: the registry locks its folder, sets its old marker aside, runs it and
writes its done marker last. Runners only do their work and say what they made (:class:`Made`).

What a runner's target is depends on its kind:

- ``source``: ``run(config, scene)``, the scene folder ``out/<scene>`` the registry found
  from the config (crawl, import-folder, synth, megascenes);
- ``scene``: ``run(config, scene)`` works on one scene folder (mine-pairs, filter, flip);
- ``dataset``: ``run(config[, out])`` works on a folder of scenes or a manifest.

A stage's entry (:mod:`doppel_data.registry.stages`) says which folder it writes: its
target, or a folder named by a config field (``folder_option``: matches and remove write
into the manifest they are given, review into its scenes). Every such folder is locked for
the run, and its stage's marker is set aside first, dataset stages included: a run killed
half-way leaves no marker, so no later stage takes half-new files for finished ones. One
stage, export, is ``staged`` instead: it writes into a folder beside its target that is
swapped in whole, marker included, because an export is published as a unit (a reader sees
the old release or the new one, never a mix) and the old one stays valid until then.
"""

from __future__ import annotations

import contextlib
import os
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from doppel_data.config import check, fingerprint
from doppel_data.errors import DoppelError, UsageError
from doppel_data.registry.stages import PAIR_MAKERS, Stage, get
from doppel_data.scene import locks, markers, paths
from doppel_data.scene.folder import Scene


@dataclass(frozen=True)
class Made:
    """What a run made, for the registry to mark.

    ``path`` is what the command prints (None: the stage printed its own output). The
    marker records ``summary``, the ``settings`` that made the output (by default the
    config's fingerprint) and the ``inputs`` it read (by default the stage's registry inputs
    in its folder). ``unchanged``: the output on disk was already current and
    nothing was written; its marker stays as it was (a staged stage only). ``error``: the run
    finished what it could and that is marked, but the command still fails with this (a
    build whose dataset was made from the scenes that did not fail)."""

    path: Path | None
    summary: dict[str, Any] = field(default_factory=dict)
    settings: str | None = None
    inputs: dict[str, Path] | None = None
    unchanged: bool = False
    error: DoppelError | None = None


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
    """Declare ``name`` done in ``target``: its marker, with its settings and the inputs it
    read. :func:`call` finishes every run this way; benchmarks call it to declare work that
    was done elsewhere."""
    made = Made(None, summary or {}, settings=settings, inputs=inputs)
    return _write_marker(name, name, config, Scene.of(target).root, made)


def _write_marker(stage: str, marker: str, config: Any, folder: Path, made: Made) -> Path:
    """``marker`` in ``folder`` for a run of ``stage``: the run's settings (by default the
    config's fingerprint) and inputs (by default the stage's registry inputs there)."""
    return markers.write(
        folder,
        marker,
        settings=fingerprint(config) if made.settings is None else made.settings,
        inputs=inputs_of(stage, Scene(folder)) if made.inputs is None else made.inputs,
        summary=made.summary,
    )


def up_to_date(name: str, config: Any, scene: Scene) -> bool:
    """Done with these settings on the very input files it would read now."""
    return markers.is_current(
        scene.root, name, settings=fingerprint(config), inputs=inputs_of(name, scene)
    )


def source_folder(config: Any, out_dir: Path) -> Path:
    """Where a source stage makes its scene: ``out_dir/<scene>``, the name checked here."""
    return out_dir / paths.scene_name(config.scene_name())


def _reads_only(config: Any) -> bool:
    """A run that writes nothing of its folder: a dry run, or what the config says."""
    if getattr(config, "dry_run", False):
        return True
    reads_only = getattr(config, "reads_only", None)
    return bool(reads_only()) if callable(reads_only) else False


def written_folder(stage: Stage, config: Any, target: Any) -> Path | None:
    """The folder a run writes (and locks): the scene, the stage's output folder, or the one
    its config names; none for a run that writes nothing."""
    if _reads_only(config):
        return None
    own = getattr(config, "written_folder", None)
    if callable(own):  # the config knows (megadepth --megascenes: one scene of OUT)
        return Path(own(target))
    if stage.folder_option is not None:
        return Path(getattr(config, stage.folder_option))
    if stage.kind == "source":
        return source_folder(config, target)
    if stage.kind == "scene":
        return Scene.of(target).root
    return target if stage.writes_folder and target is not None else None


def marker_name(stage: Stage, config: Any) -> str:
    """The marker a run writes: the stage's name (with the value of ``marker_by``)."""
    if stage.marker_by is None:
        return stage.name
    return f"{stage.name}-{getattr(config, stage.marker_by)}"


def _runner_target(stage: Stage, config: Any, target: Any) -> tuple[Any, ...]:
    if stage.kind == "source":
        return (Scene(source_folder(config, target)),)
    if stage.kind == "scene":
        return (Scene.of(target),)
    return () if target is None else (target,)


def _made(result: Made | Path | None) -> Made:
    return result if isinstance(result, Made) else Made(result)


def call(
    name: str,
    config: Any,
    target: Any = None,
    *,
    wait: bool = False,
    nested: bool = False,
    probe: bool = True,
    **extra: Any,
) -> Path | None:
    """Run a stage as every caller must: options checked, its folder locked, its old marker
    set aside, the run, its marker written last. A stage that runs another on the folder it
    holds passes ``nested`` (the lock is its own). ``probe``: ask the hosts the run needs
    whether they are there first (a build asked them all before its first unit, so its units
    do not: a probe goes around the politeness gate, which holds their requests). Returns
    what the command prints."""
    stage = get(name)
    check(config)
    folder = written_folder(stage, config, target)
    if probe:
        reachable(config, stage, folder)
    args = _runner_target(stage, config, target)
    runner = stage.load()
    if folder is None:
        return _made(runner(config, *args, **extra)).path
    hold: contextlib.AbstractContextManager[None] = contextlib.nullcontext()
    if not nested:
        hold = locks.hold(folder, name, wait=wait)
    with hold:
        if stage.staged:
            return _staged(stage, config, folder, lambda tmp: runner(config, *args, staging=tmp))
        if stage.marks_parts:  # each part marked as it finishes, kept by a rerun
            extra["parts"] = Parts(marker_name(stage, config), config)
        run = lambda: runner(config, *args, **extra)  # noqa: E731
        return _marked(stage, config, folder, run)


def reachable(config: Any, stage: Stage | None = None, folder: Path | None = None) -> None:
    """Each host the run will ask (its config's ``hosts()``) answers, or the run ends here in
    one line, exit 3, before any folder is made (:mod:`doppel_data.web.reach`). A run whose
    marker in ``folder`` is current asks nothing, not even whether the host is there."""
    hosts = getattr(config, "hosts", None)
    if hosts is None or not hosts():
        return
    if stage is not None and folder is not None:
        marker = marker_name(stage, config)
        inputs = inputs_of(stage.name, Scene(folder))
        if markers.is_current(folder, marker, settings=fingerprint(config), inputs=inputs):
            return
    from doppel_data.web import reach
    from doppel_data.web.http import require_contact, user_agent

    contact = getattr(config, "contact", None)
    for url in hosts():  # Wikimedia's policy first: not even the probe goes out without one
        require_contact(url, contact)
    timeout = float(getattr(config, "timeout", 30.0))
    reach.require(hosts(), user_agent=user_agent(contact), timeout=timeout)


@dataclass(frozen=True)
class Parts:
    """The markers of the subfolders a run of many parts writes (megadepth's scenes), each
    its own: a part found current is kept, and a part is marked the moment it is finished,
    so a killed run's rerun redoes only the parts that were not."""

    name: str  # the marker's name
    config: Any

    def current(self, folder: Path) -> bool:
        """Finished by a run with these settings."""
        return markers.is_current(folder, self.name, settings=fingerprint(self.config), inputs={})

    def begin(self, folder: Path) -> None:
        """The part is about to be (re)written: its old marker goes first."""
        markers.clear(folder, self.name)

    def done(self, folder: Path, summary: dict[str, Any]) -> None:
        """The part is written: its marker, last."""
        complete(self.name, self.config, folder, summary, inputs={})


def _marked(stage: Stage, config: Any, folder: Path, run: Callable[[], Any]) -> Path | None:
    """Set the old marker aside, run, and mark what it made (nothing when it fails)."""
    name = marker_name(stage, config)
    if stage.marks:
        markers.retire(folder, name)
    try:
        made = _made(run())
    finally:
        markers.drop_previous(folder, name)
    if stage.marks:
        _mark(stage, config, folder, made)
    if made.error is not None:
        raise made.error
    return made.path


def _mark(stage: Stage, config: Any, folder: Path, made: Made) -> None:
    """The run's marker in ``folder``, named for the run (:func:`marker_name`)."""
    _write_marker(stage.name, marker_name(stage, config), config, folder, made)


def _staged(stage: Stage, config: Any, folder: Path, run: Callable[[Path], Any]) -> Path | None:
    """Run into a folder beside ``folder``, mark it there, and swap it in whole; a run that
    found its output current (or failed) leaves ``folder`` as it was."""
    tmp = folder.parent / f".{folder.name}.partial-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    try:
        made = _made(run(tmp))
        if not made.unchanged:
            _mark(stage, config, tmp, made)
            _swap(tmp, folder)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)  # gone already once swapped in
    return made.path


def _swap(new: Path, folder: Path) -> None:
    old = folder.parent / f".{folder.name}.old-{os.getpid()}"
    if folder.exists():
        folder.rename(old)
    new.rename(folder)
    shutil.rmtree(old, ignore_errors=True)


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
