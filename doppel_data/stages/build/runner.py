"""``doppel-data build``: the whole dataset from a landmark list, resumable, local or on Ray.

Per scene: source (crawl, import-folder or synth), mine-pairs with the mislabel filter, flip
(training scenes), or for a ``megadepth`` row megadepth --megascenes; then once: megadepth
(with ``--megadepth``), split, validate, report.
Layout: ``OUT/scenes/<scene>``, ``OUT/megadepth``, ``OUT/manifest``, ``OUT/report``,
``OUT/build.json`` (the summary). Every stage is reached through the registry
(:mod:`doppel_data.registry`); this module imports none of them.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import signal
import threading
import tomllib
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from doppel_data import registry
from doppel_data.config import digest
from doppel_data.errors import DoppelError, UsageError
from doppel_data.labels.landmarks import read_lists, write_landmarks
from doppel_data.scene import markers
from doppel_data.scene.files import write_json
from doppel_data.scene.folder import split_inputs
from doppel_data.stages.build import backends, tasks
from doppel_data.stages.build.config import BuildConfig

log = logging.getLogger(__name__)


class BuildFailed(DoppelError):
    """Scenes failed: the exit code is their most common failure's (3: a server unreachable)."""

    def __init__(self, message: str, exit_code: int = 1) -> None:
        super().__init__(message)
        self.exit_code = exit_code


LISTED = 10  # failed scenes named one by one in the message; build.json has them all


def failure_summary(failed: dict[str, dict[str, Any]], total: int, where: Path) -> BuildFailed:
    """How many scenes failed at which stage, the most common reasons with their counts (a
    scene's own name taken out, so that one cause counts once), then the first scenes."""
    stages_ = Counter(r["stage"] for r in failed.values())
    reasons = Counter(str(r.get("error")).replace(s, "<scene>") for s, r in failed.items())
    codes = Counter(int(r.get("exit_code", 1)) for r in failed.values())
    lines = [
        f"{len(failed)}/{total} scenes failed ("
        + ", ".join(f"{n} at {stage}" for stage, n in stages_.most_common())
        + "):"
    ]
    lines += [f"  {n}x {reason}" for reason, n in reasons.most_common(5)]
    if len(reasons) > 5:
        lines.append(f"  ... and {len(reasons) - 5} other reasons")
    named = sorted(failed.items())[:LISTED]
    lines += [f"{s}: {r['stage']} failed: {r.get('error')}" for s, r in named]
    if len(failed) > LISTED:
        lines.append(f"... and {len(failed) - LISTED} more scenes")
    lines.append(f"every scene's result: {where}")
    return BuildFailed("\n".join(lines), codes.most_common(1)[0][0])


def settings_from(config: BuildConfig) -> dict[str, dict]:
    """Stage options from the TOML file, checked against the stages' fields."""
    settings: dict[str, dict] = {}
    if config.config is not None:
        if not config.config.is_file():
            raise UsageError(f"--config {config.config}: no such file")
        try:
            data = tomllib.loads(config.config.read_text())
        except tomllib.TOMLDecodeError as e:
            raise UsageError(f"--config {config.config}: {e}") from None
        for section, values in data.items():
            if section in tasks.RENAMED:
                log.warning("--config: [%s] is now [%s]", section, tasks.RENAMED[section])
                section = tasks.RENAMED[section]
            if section not in tasks.SECTIONS:
                raise UsageError(
                    f"--config: unknown section [{section}]; use {', '.join(tasks.SECTIONS)}"
                )
            if not isinstance(values, dict):
                raise UsageError(f"--config: [{section}] must be a table of options")
            # names, types and bounds checked now, before any scene runs
            settings[section] = tasks.section_options(section, values)
    tasks.colmap_settings(settings)  # refuses COLMAP settings outside [colmap] and [mine-pairs]
    crawl_opts = settings.setdefault("crawl", {})
    for key in ("api_url", "contact"):
        if getattr(config, key):
            crawl_opts[key] = getattr(config, key)
    return settings


def _backend(config: BuildConfig, settings: dict, scenes_dir: Path) -> Any:
    max_downloads = settings.get("crawl", {}).get("downloads", 2)
    if config.executor == "local":
        if config.workers <= 1:
            return backends.Inline(settings, scenes_dir, max_downloads)
        return backends.Pool(settings, scenes_dir, max_downloads, config.workers)
    if config.executor == "ray":
        return backends.Ray(settings, scenes_dir, max_downloads, config.address, config.mine_cpus)
    raise UsageError(f"--executor {config.executor}: use local or ray")


def run(config: BuildConfig, out_dir: Path) -> registry.Made:
    """Build everything; returns the report's index.html (exit 1 when any scene failed)."""
    settings = settings_from(config)
    rows = read_lists(
        config.landmarks, config.flip_landmarks, packaged_flip=config.landmarks is None
    )
    scenes_dir = out_dir / "scenes"
    for asks in tasks.asking(rows, settings, scenes_dir):  # every host answers, or exit 3 now
        registry.reachable(asks)
    scenes_dir.mkdir(parents=True, exist_ok=True)
    summary: dict[str, list[dict]] = {}
    counts: Counter = Counter()
    workers = config.workers if config.executor == "local" else len(rows)

    def on_result(results: list[dict]) -> None:
        scene = results[0]["scene"]
        summary[scene] = results
        counts["failed" if results[-1]["status"] == "failed" else "done"] += 1
        left = len(rows) - sum(counts.values())
        running = min(left, workers)
        log.info(
            "scenes: %d done, %d running, %d waiting, %d failed; %s: %s",
            counts["done"],
            running,
            left - running,
            counts["failed"],
            scene,
            ", ".join(f"{r['stage']} {r['status']}" for r in results),
        )

    log.info("building %d scenes with the %s executor", len(rows), config.executor)
    backend = _backend(config, settings, scenes_dir)
    close = getattr(backend, "close", lambda abort=False: None)
    try:
        with _terminate_as_interrupt():
            backends.drive(rows, backend, on_result)
            permits = backend.permits()
    except BaseException:
        close(abort=True)
        raise
    close()
    failed = {s: r[-1] for s, r in summary.items() if r[-1]["status"] == "failed"}
    write_json(
        out_dir / "build.json", {"scenes": summary, "failed": sorted(failed), "permits": permits}
    )
    summary_error = failure_summary(failed, len(rows), out_dir / "build.json") if failed else None
    if summary_error is not None and len(failed) == len(rows):
        raise summary_error  # nothing to split: say why every scene failed
    try:
        index = finish(config, settings, rows, out_dir)
    except DoppelError as e:
        if summary_error is None:
            raise
        raise BuildFailed(f"{summary_error}\nthen: {e}", summary_error.exit_code) from None
    # the dataset of the scenes that finished is done (and marked); the command still fails
    return dataclasses.replace(index, error=summary_error)


@contextlib.contextmanager
def _terminate_as_interrupt() -> Iterator[None]:
    """SIGTERM ends the build as Ctrl-C does: workers stopped, a one-line message."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _config(name: str, **opts: Any) -> Any:
    return tasks.build_config(name, opts)


def finish(
    config: BuildConfig, settings: dict[str, dict], rows: list[dict], out_dir: Path
) -> registry.Made:
    """The once-per-build stages, skipped when their inputs and options did not change."""
    scenes_dir = out_dir / "scenes"
    md_dir = None
    if any(r["split"] == "megadepth" for r in rows):
        md_dir = tasks.megadepth_dir(scenes_dir)
    if config.megadepth is not None:
        md_dir = tasks.megadepth_dir(scenes_dir)
        test = [r["scene"] for r in rows if r["split"] == "test"]
        md = {**tasks.stage_options("megadepth", settings), "folder": config.megadepth}
        md["exclude"] = sorted(set(md.get("exclude", [])) | set(test))
        registry.call("megadepth", _config("megadepth", **md), md_dir)
    listed = write_landmarks(rows, out_dir / "landmarks.csv")  # every list, as split reads it
    paths = {"scenes": scenes_dir, "landmarks": listed, "megadepth": md_dir}
    # a failed scene is in build.json; the dataset is made of the scenes that finished
    split_opts = {"skip_unfinished": True, **settings.get("split", {}), **paths}
    split_cfg = _config("split", **split_opts)
    manifest = out_dir / "manifest"
    inputs = split_inputs({"scenes": scenes_dir, "megadepth": md_dir})
    inputs["landmarks"] = listed
    key = digest(settings)
    index = out_dir / "report" / "index.html"
    if _finished(out_dir, key, inputs, manifest, index):
        log.info("split, validate and report are up to date")
        return registry.Made(index, settings=key, inputs=inputs)
    registry.call("split", split_cfg, manifest)
    registry.call("validate", _config("validate", manifest_dir=manifest))
    if "matches" in settings:  # off unless the TOML has a [matches] section
        opts = {**settings["matches"], "manifest_dir": manifest}
        registry.call("matches", _config("matches", **opts))
    rep = {**settings.get("report", {}), "manifest_dir": manifest}
    page = registry.call("report", _config("report", **rep), out_dir / "report")
    return registry.Made(page, settings=key, inputs=inputs)


def _finished(
    out_dir: Path, key: str, inputs: dict[str, Path], manifest: Path, index: Path
) -> bool:
    """The last build (whose marker this run set aside) had these settings and inputs, and
    its split and report finished (a build killed inside either left no marker there)."""
    if not index.is_file():
        return False
    if not markers.previous_is_current(out_dir, "build", settings=key, inputs=inputs):
        return False
    return all(markers.read(d, s) for d, s in ((manifest, "split"), (index.parent, "report")))
