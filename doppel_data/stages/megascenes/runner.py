"""Stage 1, ``doppel-data megascenes``: a MegaScenes scene -> a labelled, paired scene folder.

MegaScenes (Tung et al., ECCV 2024) publishes, per Commons landmark, the photos by
subcategory and a COLMAP database with verified two-view geometries. This stage reads the
scene's index rows and ``subcats.json``, labels the photos by the crawl's rules
(:mod:`.labels`), fetches the database (never the descriptors) and only the labelled photos,
writes ``images.parquet``, ``categories.parquet`` and ``pairs.parquet`` (:mod:`.pairs`),
runs the mislabel filter and marks the scene: ``filter``, ``flip``, ``split`` and the rest
take it like a mined one. What it read of the bucket is kept in ``.state/megascenes/``, so a
second run fetches nothing. docs/megascenes.md has the costs and the differences.
"""

from __future__ import annotations

import hashlib
import json
import logging
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from doppel_data import registry
from doppel_data.bucket import layout, metadata
from doppel_data.bucket.roots import Missing, Root, open_bucket
from doppel_data.errors import UsageError
from doppel_data.images.decode import decode
from doppel_data.labels import decisions
from doppel_data.labels.geo import label_rows, log_labels
from doppel_data.progress import progress_bar
from doppel_data.scene import schemas
from doppel_data.scene.files import write_bytes_atomic, write_frame, write_table
from doppel_data.scene.folder import Scene
from doppel_data.stages.megascenes.config import MegaScenesConfig
from doppel_data.stages.megascenes.labels import category_nodes, image_row, photo_label
from doppel_data.stages.megascenes.pairs import check_database, scene_pairs
from doppel_data.web.walk import CategoryNode

log = logging.getLogger(__name__)

STAGE = "megascenes"


def run(config: MegaScenesConfig, scene: Scene) -> registry.Made:
    """Import one scene into its folder ``out/<scene>``; returns the scene folder."""
    state = scene.state_dir / "megascenes"
    root = open_bucket(config)
    scene_id, category, index = _snapshot(config, root, state)
    subcats = metadata.read_subcats(_optional(root, layout.subcats_key(scene_id), state), category)
    nodes = category_nodes(subcats, set(index["subcat"]))
    if not any(n.label for n in nodes):
        raise UsageError(
            f"MegaScenes scene {scene_id} ({category}): none of its {len(nodes) - 1} "
            "subcategories has a direction word; nothing to label"
        )
    rows, files = _rows(config, scene, scene_id, index, nodes, root, state)
    db = scene.megascenes_database
    _fetch_database(root, scene_id, db)
    _download(config, root, scene, scene_id, rows, files)
    _write(config, scene, rows, files, nodes, db)
    counts = _counts(rows, scene, root)
    return registry.Made(scene.root, {"scene_id": scene_id, "category": category, **counts})


def _snapshot(config: MegaScenesConfig, root: Root, state: Path) -> tuple[int, str, pd.DataFrame]:
    """The scene's id, name and index rows: read from the bucket once, then from the scene."""
    info, rows = state / "scene.json", state / "index.parquet"
    if info.is_file() and rows.is_file():
        known = json.loads(info.read_text())
        if known.get("ref") == config.scene_ref.strip():
            return known["scene_id"], known["category"], pq.read_table(rows).to_pandas()
    categories = metadata.read_categories(root.cached(layout.CATEGORIES))
    scene_id, category = metadata.resolve(config.scene_ref, categories)
    table = metadata.index_rows(root.cached(layout.INDEX), category)
    if table.num_rows == 0:
        raise UsageError(f"MegaScenes scene {scene_id} ({category}) has no photos in the index")
    write_table(table, rows)
    write_bytes_atomic(
        info,
        json.dumps(
            {"ref": config.scene_ref.strip(), "scene_id": scene_id, "category": category}
        ).encode(),
    )
    log.info("%s: scene %d, %s index rows", category, scene_id, f"{table.num_rows:,}")
    return scene_id, category, table.to_pandas()


def _optional(root: Root, key: str, state: Path) -> Path | None:
    """A bucket file kept in the scene's state folder; None when the bucket has none (which
    is remembered too: a rerun asks nothing)."""
    dest = state / f"{hashlib.sha1(key.encode()).hexdigest()[:16]}-{Path(key).name}"
    absent = dest.with_name(dest.name + ".absent")
    if absent.exists():
        return None
    try:
        root.fetch(key, dest)
    except Missing:
        write_bytes_atomic(absent, key.encode())
        return None
    return dest


def _rows(
    config: MegaScenesConfig,
    scene: Scene,
    scene_id: int,
    index: pd.DataFrame,
    nodes: list[CategoryNode],
    root: Root,
    state: Path,
) -> tuple[list[dict[str, Any]], list[list[tuple[str, str]]]]:
    """One images.parquet row per photo (a file under two subcategories is one photo), and
    each photo's (subcategory, file) places."""
    labels = {n.title: n for n in nodes}
    index = index.assign(  # one photo per file: its copies (one a subcategory) grouped
        file=[
            layout.name_key(f) if f else layout.photo(i)[1]
            for f, i in zip(index["image_name"], index["image"], strict=True)
        ]
    )
    groups = index.groupby("file", sort=True)
    geometry = config.landmark() is not None
    raw: dict[str, dict[str, metadata.PhotoMetadata]] = {}
    rows, files = [], []
    for file, group in groups:
        entries = group.sort_values("subcat").to_dict("records")
        wanted = geometry or photo_label([e["subcat"] for e in entries], labels)[0]
        meta = _metadata(entries, str(file), raw, root, scene_id, state) if wanted else None
        meta = meta or metadata.PhotoMetadata()
        rows.append(image_row(scene.name, scene_id, entries, labels, meta, geometry))
        files.append([(e["subcat"], str(file)) for e in entries])
    log_labels(label_rows(rows, config), config)
    return rows, files


def _metadata(
    entries: list[dict[str, Any]],
    file: str,
    raw: dict[str, dict[str, metadata.PhotoMetadata]],
    root: Root,
    scene_id: int,
    state: Path,
) -> metadata.PhotoMetadata | None:
    """What the first subcategory whose raw_metadata.json knows the photo says of it (each
    file fetched once)."""
    for e in entries:
        if e["subcat"] not in raw:
            key = layout.raw_metadata_key(scene_id, e["subcat"])
            raw[e["subcat"]] = metadata.read_raw_metadata(_optional(root, key, state))
        found = raw[e["subcat"]].get(file)  # both keyed by layout.name_key
        if found is not None:
            return found
    return None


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


def local_path(key: str) -> str:
    """Where a picture goes in the scene: named by its bucket key, so a rerun finds it."""
    suffix = Path(key).suffix.lower() or ".jpg"
    return f"images/{hashlib.sha1(key.encode()).hexdigest()[:20]}{suffix}"


def _download(
    config: MegaScenesConfig,
    root: Root,
    scene: Scene,
    scene_id: int,
    rows: list[dict[str, Any]],
    files: list[list[tuple[str, str]]],
) -> None:
    """The labelled photos only, ``--downloads`` at once; each checked to decode."""
    todo = [k for k, r in enumerate(rows) if r["direction"]]
    for row in rows:
        if not row["direction"]:
            row["reason"] = row["direction_rule"] or "no direction label"
    with (
        progress_bar("downloading", total=len(todo)) as advance,
        ThreadPoolExecutor(max_workers=config.downloads) as pool,
    ):
        jobs = {
            pool.submit(
                _picture, config, root, scene, layout.picture_key(scene_id, *files[k][0])
            ): k
            for k in todo
        }
        for job in as_completed(jobs):
            rows[jobs[job]].update(job.result())
            advance(1)


def _picture(config: MegaScenesConfig, root: Root, scene: Scene, key: str) -> dict[str, Any]:
    """Fetch one picture (nothing when it is there), check it; its row's file columns."""
    rel = local_path(key)
    dest = scene.root / rel
    try:
        root.fetch(key, dest)
        data = dest.read_bytes()
        width, height, _ = decode(data, config.max_pixels)
    except Missing as e:
        return {"status": "failed", "reason": str(e)}
    except ValueError as e:
        dest.unlink(missing_ok=True)  # a corrupt file is fetched again next time
        return {"status": "failed", "reason": str(e)}
    return {
        "status": "ok",
        "reason": None,
        "url": root.address(key),
        "local_path": rel,
        "local_width": width,
        "local_height": height,
        "sha1": hashlib.sha1(data).hexdigest(),
        "size_bytes": len(data),
    }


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
