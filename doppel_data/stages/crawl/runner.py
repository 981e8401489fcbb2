"""Stage 1, ``doppel-data crawl``: a Commons category tree -> labelled images on disk.

Writes ``DIR/<scene>/images/``, ``images.parquet``, ``categories.parquet`` and, last, its
marker ``.doppel/crawl.json``. Resume state lives in ``DIR/<scene>/.state/crawl.sqlite``
(see :mod:`doppel_data.stages.crawl.state` and docs/crawl.md). This module orchestrates; the jobs
are :mod:`.listing`, :mod:`.labels`, :mod:`.plan`, :mod:`.download` and :mod:`.summary`.
"""

from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path
from typing import Any

import pyarrow as pa

from doppel_data import registry
from doppel_data.config import digest, fingerprint
from doppel_data.errors import UsageError
from doppel_data.scene import schemas
from doppel_data.scene.files import write_table
from doppel_data.scene.folder import Scene
from doppel_data.stages.crawl.config import THUMB_STEPS, CrawlConfig
from doppel_data.stages.crawl.download import download_all
from doppel_data.stages.crawl.labels import read_overrides
from doppel_data.stages.crawl.listing import list_files
from doppel_data.stages.crawl.plan import finish_rows, plan
from doppel_data.stages.crawl.state import CrawlState
from doppel_data.stages.crawl.summary import categories_table, print_tree, summarize
from doppel_data.web.api import MediaWikiAPI, connect
from doppel_data.web.gates import Gate
from doppel_data.web.http import is_wikimedia, politeness_of, require_contact
from doppel_data.web.walk import walk

log = logging.getLogger(__name__)

LISTING_KEYS = (
    "category",
    "api_url",
    "max_depth",
    "width",
    "original",
    "trust_counts",
    "lat",
    "lon",
)


def validate(config: CrawlConfig) -> None:
    """Refuse settings that would get us blocked or that can't work, before any request."""
    if not config.original and config.width not in THUMB_STEPS:
        steps = ", ".join(map(str, THUMB_STEPS))
        raise UsageError(
            f"--width {config.width} is not a Wikimedia standard thumbnail width ({steps}); "
            "Commons answers 429 for other widths. Pick one of them or use --original."
        )
    if config.downloads < 1 or (is_wikimedia(config.api_url) and config.downloads > 2):
        raise UsageError("--downloads must be 1 or 2 on Wikimedia hosts (their policy), and >= 1")
    if config.max_depth < 0:
        raise UsageError("--max-depth must be >= 0")
    require_contact(config.api_url, config.contact)


def run(config: CrawlConfig, scene: Scene, *, gate: Gate | None = None) -> Path | registry.Made:
    """Crawl one category into its scene folder ``out/<scene>``; returns the folder. ``gate``
    shares the politeness permits with other crawls (a build; see doppel_data.stages.build)."""
    validate(config)
    overrides = read_overrides(config.directions)
    api = connect(
        config.api_url,
        politeness_of(config),
        gate=gate,
        user=config.bot_user,
        password=config.bot_password,
    )
    if config.dry_run:
        nodes, _ = _walk(config, api, overrides)
        print_tree(nodes)
        return scene.root
    params = _params(config, overrides)
    state = CrawlState(scene.state_dir / "crawl.sqlite")
    try:
        summary = _crawl(config, scene, state, api, overrides, params)
    finally:
        state.close()
    return registry.Made(scene.root, summary)


def _with_position(config: CrawlConfig, state: CrawlState) -> CrawlConfig:
    """The settings with the landmark's position: --lat and --lon, or else the root
    category's {{Object location}} (found by the walk)."""
    if config.landmark() is not None:
        return config
    found = json.loads(state.get_meta("object_location") or "null")
    if not found:
        return config
    log.info("the landmark is at %.6f, %.6f ({{Object location}} of %s)", *found, config.category)
    return dataclasses.replace(config, lat=found[0], lon=found[1])


def _walk(config: CrawlConfig, api: MediaWikiAPI, overrides: dict[str, str | None]):
    return walk(
        api,
        config.category,
        max_depth=config.max_depth,
        overrides=overrides,
        trust_counts=config.trust_counts,
    )


def _params(config: CrawlConfig, overrides: dict[str, str | None]) -> dict[str, Any]:
    """What decides a crawl's listing, and its whole output."""
    return {
        "listing": fingerprint(config, keys=LISTING_KEYS),
        "settings": fingerprint(config),
        "overrides": digest(sorted(overrides.items())),
    }


def _crawl(
    config: CrawlConfig,
    scene: Scene,
    state: CrawlState,
    api: MediaWikiAPI,
    overrides: dict[str, str | None],
    params: dict[str, Any],
) -> dict[str, Any]:
    """List, plan and download; the summary its marker records."""
    for tmp in scene.images_dir.glob(".tmp-*"):
        tmp.unlink()  # partial downloads of a killed run
    listing_key = f"{params['listing']}:{params['overrides']}"
    if state.get_meta("listing") != listing_key or config.force:
        state.reset_listing()
        state.set_meta("listing", listing_key)
    if not state.walked():
        nodes, edges = _walk(config, api, overrides)
        state.set_meta("object_location", json.dumps(nodes[0].position))  # before "walked"
        state.save_walk(nodes, edges)
    geo = _with_position(config, state)
    list_files(geo, state, api)
    rows, jobs = plan(geo, scene.name, state)
    download_all(config, state, api.client, jobs, scene.images_dir)
    records = [r.record() for r in finish_rows(rows, state.downloads())]
    write_table(pa.Table.from_pylist(records, schema=schemas.IMAGES), scene.images)
    write_table(categories_table(scene.name, state), scene.categories)
    counts = summarize(records, api.requests)
    return {"params": params, "counts": counts, "api_requests": api.requests}
