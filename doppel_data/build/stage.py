"""``doppel-data build``: the whole dataset from a landmark list, resumable, local or on Ray.

Per scene: source (crawl, import-folder or synth), mine-pairs with the KNN filter, flip
(training scenes); then once: megadepth (with ``--megadepth``), split, validate, report.
Layout: ``OUT/scenes/<scene>``, ``OUT/megadepth``, ``OUT/manifest``, ``OUT/report``,
``OUT/build.json`` (the summary).
"""

from __future__ import annotations

import hashlib
import json
import logging
import tomllib
from collections import Counter
from dataclasses import dataclass, fields
from pathlib import Path

from doppel_data import crawl, validate
from doppel_data.build import executors
from doppel_data.config import option
from doppel_data.errors import DoppelError, UsageError
from doppel_data.flip import stage as flip
from doppel_data.landmarks import read_landmarks
from doppel_data.megadepth import stage as megadepth
from doppel_data.mine import stage as mine
from doppel_data.parquet_io import write_json
from doppel_data.report import stage as report
from doppel_data.sources import synth
from doppel_data.split import stage as split

log = logging.getLogger(__name__)

SECTIONS = {
    "crawl": crawl.CrawlConfig, "synth": synth.SynthConfig, "mine": mine.MineConfig,
    "flip": flip.FlipConfig, "megadepth": megadepth.MegaDepthConfig,
    "split": split.SplitConfig, "report": report.ReportConfig,
}  # fmt: skip


class BuildFailed(DoppelError):
    exit_code = 1


@dataclass(kw_only=True)
class BuildConfig:
    """What to build and where to run it."""

    landmarks: Path = option(Path("manifests/landmarks.csv"), argument=True,
                             help="CSV of scene,category,split (category: Commons, folder:PATH "
                                  "or synth:SEED).")  # fmt: skip
    config: Path | None = option(
        None, help="TOML with [crawl], [mine], [flip], [split] ... sections; flags override it."
    )
    api_url: str | None = option(None, help="api.php for Commons categories (overrides [crawl]).")
    contact: str | None = option(
        None, envvar="DOPPEL_DATA_CONTACT", help="Contact for the User-Agent (overrides [crawl])."
    )
    megadepth: Path | None = option(None, help="MegaDepth root; its pairs join the training set.")
    executor: str = option("local", help="local (a process pool) or ray.")
    address: str | None = option(None, help="Ray cluster address (default: start a local one).")
    workers: int = option(1, help="Scenes at once with the local executor.")
    mine_cpus: int = option(2, help="CPUs a mining task asks Ray for.")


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
            if section not in SECTIONS:
                raise UsageError(
                    f"--config: unknown section [{section}]; use {', '.join(SECTIONS)}"
                )
            known = {f.name for f in fields(SECTIONS[section])}
            bad = sorted(set(values) - known)
            if bad:
                raise UsageError(f"--config [{section}]: unknown option {bad[0]}")
            settings[section] = dict(values)
    crawl_opts = settings.setdefault("crawl", {})
    for key in ("api_url", "contact"):
        if getattr(config, key):
            crawl_opts[key] = getattr(config, key)
    return settings


def run(config: BuildConfig, out_dir: Path) -> Path:
    """Build everything; returns the report's index.html (exit 1 when any scene failed)."""
    settings = settings_from(config)
    rows = read_landmarks(config.landmarks)
    scenes_dir = out_dir / "scenes"
    scenes_dir.mkdir(parents=True, exist_ok=True)
    summary: dict[str, list[dict]] = {}
    counts = Counter()

    def on_result(results: list[dict]) -> None:
        scene = results[0]["scene"]
        summary[scene] = results
        counts["failed" if results[-1]["status"] == "failed" else "done"] += 1
        left = len(rows) - sum(counts.values())
        running = min(left, config.workers if config.executor == "local" else left)
        log.info("scenes: %d done, %d running, %d waiting, %d failed; %s: %s", counts["done"],
                 running, left - running, counts["failed"], scene,
                 ", ".join(f"{r['stage']} {r['status']}" for r in results))  # fmt: skip

    log.info("building %d scenes with the %s executor", len(rows), config.executor)
    if config.executor == "local":
        executors.run_local(rows, settings, scenes_dir, config.workers, on_result)
        permits = None
    elif config.executor == "ray":
        try:
            import ray  # noqa: F401
        except ImportError:
            raise UsageError(
                "--executor ray: install the extra, pip install 'doppel-data[ray]'"
            ) from None
        permits = executors.run_ray(
            rows, settings, scenes_dir, config.address, config.mine_cpus, on_result
        )
    else:
        raise UsageError(f"--executor {config.executor}: use local or ray")
    failed = {s: r[-1] for s, r in summary.items() if r[-1]["status"] == "failed"}
    write_json(
        out_dir / "build.json", {"scenes": summary, "failed": sorted(failed), "permits": permits}
    )
    index = finish(config, settings, rows, out_dir)
    if failed:
        lines = [f"{s}: {r['stage']} failed: {r.get('error')}" for s, r in sorted(failed.items())]
        head = f"{len(failed)}/{len(rows)} scenes failed (see {out_dir / 'build.json'}):"
        raise BuildFailed("\n".join([head, *lines]))
    return index


def finish(config: BuildConfig, settings: dict[str, dict], rows: list[dict], out_dir: Path) -> Path:
    """The once-per-build stages, skipped when their inputs and options did not change."""
    scenes_dir = out_dir / "scenes"
    md_dir = None
    if config.megadepth is not None:
        md_dir = out_dir / "megadepth"
        test = [r["scene"] for r in rows if r["split"] == "test"]
        md = {**settings.get("megadepth", {}), "root": config.megadepth}
        md["exclude"] = sorted(set(md.get("exclude", [])) | set(test))
        megadepth.run(megadepth.MegaDepthConfig(**md), md_dir)
    paths = {"scenes": scenes_dir, "landmarks": config.landmarks, "megadepth": md_dir}
    split_cfg = split.SplitConfig(**{**settings.get("split", {}), **paths})
    manifest = out_dir / "manifest"
    key = _inputs_key(scenes_dir, md_dir, settings)
    marker = out_dir / ".build" / "finish.json"
    index = out_dir / "report" / "index.html"
    if marker.is_file() and json.loads(marker.read_text()).get("key") == key and index.is_file():
        log.info("split, validate and report are up to date")
        return index
    split.run(split_cfg, manifest)
    validate.run(validate.ValidateConfig(manifest_dir=manifest))
    rep = {**settings.get("report", {}), "manifest_dir": manifest}
    index = report.run(report.ReportConfig(**rep), out_dir / "report")
    write_json(marker, {"key": key})
    return index


def _inputs_key(scenes_dir: Path, md_dir: Path | None, settings: dict) -> str:
    h = hashlib.sha256(json.dumps(settings, sort_keys=True, default=str).encode())
    for root in (scenes_dir, md_dir):
        if root is None:
            continue
        for path in sorted(root.glob("*/.build/*.json")) + sorted(root.glob("*/pairs.parquet")):
            h.update(str(path.relative_to(root)).encode())
            h.update(path.read_bytes())
    return h.hexdigest()[:16]
