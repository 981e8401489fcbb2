"""Listing every file of every walked category, with its imageinfo, one transaction each."""

from __future__ import annotations

import logging

from doppel_data.progress import progress_bar
from doppel_data.stages.crawl.config import CrawlConfig
from doppel_data.stages.crawl.state import CrawlState
from doppel_data.web.api import MediaWikiAPI, file_listing

log = logging.getLogger(__name__)


def list_files(config: CrawlConfig, state: CrawlState, api: MediaWikiAPI) -> None:
    """Every file of every category not listed yet; one transaction a category."""
    todo = [c for c in state.categories() if not c["listed"]]
    with progress_bar("listing categories", total=len(todo)) as advance:
        for cat in todo:
            if cat["n_files"] == 0 and config.trust_counts:  # the wiki's own count says empty
                state.save_listing(cat["page_id"], [])
                advance(1)
                continue
            width = None if config.original else config.width
            geometry = config.landmark() is not None
            pages, _ = api.query_pages(file_listing(cat["page_id"], width, geometry))
            files = [p for pid, p in sorted(pages.items()) if pid > 0 and p.get("ns") == 6]
            for f in files:
                for ii in f.get("imageinfo", [])[:1]:
                    for key in ("url", "thumburl"):
                        if ii.get(key):
                            api.client.allow_host(ii[key])
            state.save_listing(cat["page_id"], files)
            advance(1)
    if todo:
        log.info("listed %d categories", len(todo))
