"""Stage 1, ``doppel-data megascenes``: a MegaScenes scene -> a labelled, paired scene folder.

MegaScenes (Tung et al., ECCV 2024) publishes, per Commons landmark, the photos by
subcategory and a COLMAP database with verified two-view geometries. This stage reads the
scene's index rows and ``subcats.json``, labels the photos by the crawl's rules
(:mod:`.labels`), fetches the database (never the descriptors) and only the labelled photos,
writes ``images.parquet``, ``categories.parquet`` and ``pairs.parquet`` (:mod:`.pairs`),
runs the mislabel filter and marks the scene: ``filter``, ``flip``, ``split`` and the rest
take it like a mined one. What it read of the bucket is kept in ``.state/megascenes/``
(:mod:`doppel_data.bucket.published`), so a second run fetches nothing. docs/megascenes.md has
the costs and the differences.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from doppel_data import registry
from doppel_data.bucket import layout, metadata
from doppel_data.bucket.photos import image_row, photo_label
from doppel_data.bucket.published import BucketScene, fetch_pictures
from doppel_data.bucket.roots import Missing, Root, open_bucket
from doppel_data.errors import UsageError
from doppel_data.labels import decisions
from doppel_data.labels.geo import label_rows, log_labels
from doppel_data.scene import schemas
from doppel_data.scene.files import write_frame, write_table
from doppel_data.scene.folder import Scene
from doppel_data.stages.megascenes.config import MegaScenesConfig
from doppel_data.stages.megascenes.pairs import check_database, scene_pairs
from doppel_data.web.walk import CategoryNode

log = logging.getLogger(__name__)


def run(config: MegaScenesConfig, scene: Scene) -> registry.Made:
    """Import one scene into its folder ``out/<scene>``; returns the scene folder."""
    root = open_bucket(config)
    source = BucketScene.open(root, config.scene_ref, scene.state_dir / "megascenes")
    nodes = source.categories()
    if not any(n.label for n in nodes):
        raise UsageError(
            f"MegaScenes scene {source.scene_id} ({source.category}): none of its "
            f"{len(nodes) - 1} subcategories has a direction word; nothing to label"
        )
    rows, files = _rows(config, scene, source, nodes)
    db = scene.megascenes_database
    _fetch_database(root, source.scene_id, db)
    _download(config, source, scene, rows, files)
    _write(config, scene, rows, files, nodes, db)
    counts = _counts(rows, scene, root)
    summary = {"scene_id": source.scene_id, "category": source.category, **counts}
    return registry.Made(scene.root, summary)


def _rows(
    config: MegaScenesConfig, scene: Scene, source: BucketScene, nodes: list[CategoryNode]
) -> tuple[list[dict[str, Any]], list[list[tuple[str, str]]]]:
    """One images.parquet row per photo (a file under two subcategories is one photo), and
    each photo's (subcategory, file) places."""
    labels = {n.title: n for n in nodes}
    geometry = config.landmark() is not None
    rows, files = [], []
    for file, entries in source.files().items():
        wanted = geometry or photo_label([e["subcat"] for e in entries], labels)[0]
        meta = source.metadata(file, entries) if wanted else metadata.PhotoMetadata()
        rows.append(image_row(scene.name, source.scene_id, entries, labels, meta, geometry))
        files.append([(e["subcat"], file) for e in entries])
    log_labels(label_rows(rows, config), config)
    return rows, files


def _fetch_database(root: Root, scene_id: int, db: Path) -> None:
    try:
        root.fetch(layout.database_key(scene_id), db)
    except Missing:
        raise UsageError(f"MegaScenes scene {scene_id} has no database in the bucket") from None
    try:
        check_database(db)
    except UsageError:
        db.unlink()  # nothing of it is kept: the next run fetches it again
        raise


def _download(
    config: MegaScenesConfig,
    source: BucketScene,
    scene: Scene,
    rows: list[dict[str, Any]],
    files: list[list[tuple[str, str]]],
) -> None:
    """The labelled photos only, ``--downloads`` at once; each checked to decode."""
    todo = [k for k, r in enumerate(rows) if r["direction"]]
    for row in rows:
        if not row["direction"]:
            row["reason"] = row["direction_rule"] or "no direction label"
    keys = [layout.picture_key(source.scene_id, *files[k][0]) for k in todo]
    fetched = fetch_pictures(source.root, keys, scene.root, config.max_pixels, config.downloads)
    for k, columns in zip(todo, fetched, strict=True):
        rows[k].update(columns)


def _write(
    config: MegaScenesConfig,
    scene: Scene,
    rows: list[dict[str, Any]],
    files: list[list[tuple[str, str]]],
    nodes: list[CategoryNode],
    db: Path,
) -> None:
    """images.parquet, categories.parquet, pairs.parquet, then the mislabel filter."""
    write_table(pa.Table.from_pylist(rows, schema=schemas.IMAGES), scene.images)
    write_table(_categories(scene.name, nodes, rows), scene.categories)
    review = decisions.read(scene)
    images = decisions.apply_images(pd.DataFrame(rows).assign(files=files), review)
    kept = images[(images["status"] == "ok") & images["direction"].notna()]
    pairs, names = scene_pairs(scene.name, db, kept.reset_index(drop=True), config.min_inliers)
    write_table(pa.Table.from_pandas(names, preserve_index=False), scene.megascenes_names)
    write_frame(decisions.apply_pairs(pairs, review), schemas.PAIRS, scene.pairs)
    judge = registry.get("filter")
    registry.call("filter", judge.config_class()(), scene, nested=True)


def _categories(scene: str, nodes: list[CategoryNode], rows: list[dict[str, Any]]) -> pa.Table:
    counts: dict[str, int] = {}
    for row in rows:
        for c in row["categories"]:
            counts[c] = counts.get(c, 0) + 1
    records = [
        {
            "scene": scene,
            "page_id": n.page_id,
            "title": f"Category:{n.title}",
            "depth": n.depth,
            "parent_id": n.parent_id,
            "redirect_from": None,
            "own_label": n.own.label,
            "own_rule": n.own.rule,
            "label": n.label,
            "rule": n.rule,
            "n_files": counts.get(f"Category:{n.title}", 0),
        }
        for n in nodes
    ]
    return pa.Table.from_pylist(records, schema=schemas.CATEGORIES)


def _counts(rows: list[dict[str, Any]], scene: Scene, root: Root) -> dict[str, Any]:
    pairs = pq.read_table(scene.pairs, columns=["verified", "label"]).to_pandas()
    verified = pairs[pairs["verified"]]
    counts = {
        "photos": len(rows),
        "labelled": sum(1 for r in rows if r["direction"]),
        "downloaded": sum(1 for r in rows if r["status"] == "ok"),
        "failed": sum(1 for r in rows if r["status"] == "failed"),
        "pairs_with_matches": len(pairs),
        "verified": len(verified),
        "positives": int((verified["label"] == 1).sum()),
        "negatives": int((verified["label"] == 0).sum()),
        "bytes_fetched": root.transferred,
    }
    log.info(
        "%s: %d/%d photos labelled, %d downloaded (%s bytes fetched); %s pairs with matches, "
        "%s verified: %s positives, %s negatives",
        scene.name,
        counts["labelled"],
        counts["photos"],
        counts["downloaded"],
        f"{root.transferred:,}",
        f"{len(pairs):,}",
        f"{len(verified):,}",
        f"{counts['positives']:,}",
        f"{counts['negatives']:,}",
    )
    return counts
