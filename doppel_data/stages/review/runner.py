"""``doppel-data review SCENES_DIR``: a local page to confirm or fix what mining doubted.

The page (``review/page.py``) steps through two queues: images the mislabel filter flagged, each
beside the neighbours that out-voted it, and each scene's hardest negatives and weakest
positives with their verified matches drawn. Every decision goes at once to the scene's
``review.parquet`` (:mod:`doppel_data.labels.decisions`, which every later stage reads).
``--export`` and ``--import`` move decisions between machines as CSV, without a server.
The scenes folder is locked while a server runs or an import writes, so a second one is refused.
"""

from __future__ import annotations

import logging
from pathlib import Path

import typer

from doppel_data.stages.review import catalog, record, server
from doppel_data.stages.review.config import ReviewConfig

log = logging.getLogger(__name__)


def run(config: ReviewConfig) -> Path | None:
    """Serve the page until interrupted (returns None), or export or import decisions
    (returns the CSV)."""
    data = catalog.load(config.scenes)
    if config.export_csv is not None:
        n = record.export_csv(data, config.export_csv)
        log.info("exported %d decisions of %d scenes", n, len(data))
        return config.export_csv
    if config.import_csv is not None:  # the registry holds the scenes' lock for both
        n = record.import_csv(data, config.import_csv)
        log.info("imported %d decisions", n)
        return config.import_csv
    serve(data, config)
    return None


def serve(data: dict[str, catalog.SceneData], config: ReviewConfig) -> None:
    """Until Ctrl-C (the way to stop it: every decision is on disk already)."""
    catalog.require_images(data, catalog.items(data, config.pairs))
    review = server.Review(data, config.pairs)
    if config.host != "127.0.0.1":
        log.warning(
            "--host %s: the page is reachable from other machines; anyone who has "
            "its URL (with the token) can change the labels",
            config.host,
        )
    httpd = server.serve(review, config.port, config.host)
    queue = catalog.items(data, config.pairs)
    log.info(
        "%d items to review in %d scenes; Ctrl-C stops (decisions are saved as they are taken)",
        len(queue),
        len(data),
    )
    typer.echo(server.address(httpd, review))  # the line a script (or a person) opens
    try:
        httpd.serve_forever()
    except KeyboardInterrupt:
        log.info("stopped")
    finally:
        httpd.server_close()
