"""Settings of ``doppel-data build`` (light: the CLI reads them for its help)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from doppel_data.config import option


@dataclass(kw_only=True)
class BuildConfig:
    """What to build and where to run it."""

    landmarks: Path | None = option(
        None,
        argument=True,
        help="CSV of scene,category,split (category: Commons, "
        "folder:PATH or synth:SEED); default: the list the "
        "package ships.",
    )
    flip_landmarks: Path | None = option(
        None,
        help="Second CSV of training scenes with direction subcategories (no test rows), for "
        "flip pairs; default: the package's flip-only list when LANDMARKS is the default.",
    )
    config: Path | None = option(
        None,
        help="TOML with sections colmap, crawl, megascenes, synth, mine-pairs, flip, megadepth, "
        "split, report, matches (each [name] holds that stage's options; [matches] turns on "
        "per-pair match files); flags override it.",
    )
    api_url: str | None = option(None, help="api.php for Commons categories (overrides [crawl]).")
    contact: str | None = option(
        None, envvar="DOPPEL_DATA_CONTACT", help="Contact for the User-Agent (overrides [crawl])."
    )
    megadepth: Path | None = option(None, help="MegaDepth root; its pairs join the training set.")
    executor: str = option(
        "local", choices=("local", "ray"), help="local (a process pool) or ray.", key=False
    )
    address: str | None = option(
        None, help="Ray cluster address (default: start a local one).", key=False
    )
    workers: int = option(1, min=1, help="Scenes at once with the local executor.", key=False)
    mine_cpus: int = option(2, min=1, help="CPUs a mining task asks Ray for.", key=False)
