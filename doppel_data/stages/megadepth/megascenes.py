"""``megadepth --megascenes SCENE``: MegaDepth-style pairs from a MegaScenes scene's published
reconstructions.

Every model of the scene (``reconstruct/AAA/BBB/colmap/<N>``, or the README's ``sparses/<N>``)
is fetched, its three files alone (no database, no descriptors), and read for co-visibility
(:mod:`doppel_data.colmap.models`). Overlaps are computed per registered image, as in a
MegaDepth model; then the copies of one file (a file stored under two subcategories is
registered once per copy) collapse into one photo: a pair of a file with its own copy is
dropped, and of a file pair seen several times (copies, or several models) the largest overlap
is kept.

A scene needs no sides for this, but where its photos have them (the crawl's rules over the
subcategory graph, as the import labels them) a candidate of two photos filed under opposite
sides is never a positive: a model that registered both sides as one surface (the Cup of
Doppelgangers' SfM table is the textbook case) made it co-visible by mistake. Those are
counted per model, and a model where they are at least ``--collapsed-share`` of the candidates
whose two photos are both labelled is named collapsed in the log and the marker.

Only the pictures of the written pairs are fetched; each photo carries its page id, license
and author from the index and ``raw_metadata.json``, as an imported photo does.
"""

from __future__ import annotations

import logging
import shutil
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow as pa

from doppel_data import registry
from doppel_data.bucket.layout import photo
from doppel_data.bucket.models import fetch_models
from doppel_data.bucket.photos import image_row, photo_label
from doppel_data.bucket.published import BucketScene, fetch_pictures
from doppel_data.bucket.roots import open_bucket
from doppel_data.colmap.models import ModelError, overlaps, read_tracks
from doppel_data.errors import UsageError
from doppel_data.labels.directions import pair_label
from doppel_data.sampling import sample, scene_rng
from doppel_data.scene import schemas
from doppel_data.scene.files import write_table
from doppel_data.scene.folder import Scene
from doppel_data.stages.megadepth import pairs
from doppel_data.stages.megadepth.config import MegaDepthConfig

log = logging.getLogger(__name__)

KEY = ["file_a", "file_b"]


def run(config: MegaDepthConfig, scene_dir: Path) -> registry.Made:
    """One scene's pairs into ``scene_dir`` (marked there); returns ``scene_dir``."""
    scene = Scene(scene_dir)
    root = open_bucket(config)
    source = BucketScene.open(root, str(config.megascenes), scene.state_dir / "megascenes")
    if {scene.name, source.category} & set(config.exclude):
        raise UsageError(f"MegaScenes scene {source.scene_id} ({source.category}) is excluded")
    models = fetch_models(root, source.scene_id, scene.state_dir / "megascenes" / "models")
    if not models:
        raise UsageError(
            f"MegaScenes scene {source.scene_id} ({source.category}) has no published "
            "reconstruction (reconstruct/.../colmap/0 or sparses/0)"
        )
    files = source.files()
    labels = {n.title: n for n in source.categories()}
    side = {f: photo_label([e["subcat"] for e in es], labels)[0] for f, es in files.items()}
    found, per_model = [], []
    for model in models:
        by_file, counts = model_pairs(config, model, side)
        found.append(by_file)
        per_model.append(counts)
    cand = pairs.in_range(config, _best(pd.concat(found, ignore_index=True)))
    cand = cand[~_crossing(cand, side)]
    rng = scene_rng(config.seed, "megadepth/" + scene.name)
    cand = sample(cand, config.max_pairs, rng, by=KEY)
    images, fetched = _images(config, source, scene, files, labels, cand)
    kept = cand[cand["file_a"].isin(fetched.keys()) & cand["file_b"].isin(fetched.keys())]
    pos = pd.DataFrame(
        {
            "image_a": kept["file_a"].map(fetched).to_numpy(),
            "image_b": kept["file_b"].map(fetched).to_numpy(),
            "overlap": kept["overlap"].to_numpy(),
        }
    )
    if pos.empty:
        log.warning(
            "%s: no pair of its %d model(s) has an overlap in %.2f-%.2f: an empty scene",
            scene.name,
            len(models),
            *config.overlap,
        )
        _empty_pairs(scene)
        written = {"positives": 0, "negatives": 0}
    else:
        written = pairs.write_pairs(config, scene.name, pos, images, rng, scene_dir)
    summary = _summary(source, per_model, written, len(cand) - len(kept), root.transferred)
    return registry.Made(scene_dir, summary)


def model_pairs(
    config: MegaDepthConfig, model: Path, side: dict[str, str | None]
) -> tuple[pd.DataFrame, dict[str, Any]]:
    """A model's co-visible pairs by file (copies collapsed: a file's largest overlap with
    another), and what the model gave in the overlap range, for the marker."""
    try:
        tracks = read_tracks(model)
    except ModelError:
        shutil.rmtree(model, ignore_errors=True)  # fetched again next time
        raise
    ov = overlaps(tracks)
    file_of = {name: photo(name)[1] for name in tracks.names}  # per image, not per pair
    a, b = ov["name_a"].map(file_of), ov["name_b"].map(file_of)
    known = a.isin(side.keys()) & b.isin(side.keys())
    unknown = int((~known).sum())
    ov = ov.assign(file_a=a.where(a < b, b), file_b=b.where(a < b, a))[known & (a != b)]
    by_file = _best(ov[[*KEY, "shared", "overlap"]])
    cand = pairs.in_range(config, by_file)
    cross = _crossing(cand, side)
    labelled = cand["file_a"].map(side).notna() & cand["file_b"].map(side).notna()
    share = float(cross.sum() / labelled.sum()) if labelled.any() else 0.0
    counts = {
        "model": model.name,
        "registered": len(tracks.names),
        "candidates": len(cand),
        "labelled": int(labelled.sum()),
        "cross_side": int(cross.sum()),
        "cross_share": round(share, 4),
        "collapsed": bool(cross.any() and share >= config.collapsed_share),
        "pairs_outside_index": unknown,
    }
    log.info(
        "model %s: %d registered images, %d candidate pairs in range, %d across opposite "
        "sides (%.0f%% of %d with both sides known)%s",
        model.name,
        counts["registered"],
        len(cand),
        counts["cross_side"],
        100 * share,
        counts["labelled"],
        ": collapsed, two sides registered as one surface" if counts["collapsed"] else "",
    )
    return by_file, counts


def _crossing(cand: pd.DataFrame, side: dict[str, str | None]) -> pd.Series:
    """Which pairs join photos filed under opposite sides."""
    ends = zip(cand["file_a"], cand["file_b"], strict=True)
    return pd.Series([pair_label(side[x], side[y]) == 0 for x, y in ends], cand.index, bool)


def _best(pairs_: pd.DataFrame) -> pd.DataFrame:
    """One row per file pair: of a pair seen more than once, the row of largest overlap
    (then most shared points); the rest as they are, in their order."""
    twice = pairs_.duplicated(KEY, keep=False)
    if not twice.any():
        return pairs_.reset_index(drop=True)
    order = [*KEY, "overlap", "shared"]
    best = pairs_[twice].sort_values(order, ascending=[True, True, False, False])
    return pd.concat([pairs_[~twice], best.drop_duplicates(KEY)], ignore_index=True)


def _images(
    config: MegaDepthConfig,
    source: BucketScene,
    scene: Scene,
    files: dict[str, list[dict[str, Any]]],
    labels: dict[str, Any],
    cand: pd.DataFrame,
) -> tuple[pd.DataFrame, dict[str, str]]:
    """images.parquet of the photos the pairs use, fetched (and only those); and the image
    id of each file that came."""
    used = sorted(set(cand["file_a"]) | set(cand["file_b"]))
    rows = []
    for file in used:
        meta = source.metadata(file, files[file])
        rows.append(image_row(scene.name, source.scene_id, files[file], labels, meta, False))
    keys = [source.picture_key(f, files[f]) for f in used]
    fetched = fetch_pictures(source.root, keys, scene.root, config.max_pixels, config.downloads)
    for row, columns in zip(rows, fetched, strict=True):
        row.update(columns)
    failed = [r["title"] for r in rows if r["status"] != "ok"]
    if failed:
        log.warning(
            "%s: %d pictures failed (%s ...): their pairs left out",
            scene.name,
            len(failed),
            failed[0],
        )
    table = pa.Table.from_pylist(rows, schema=schemas.IMAGES)
    write_table(table, scene.images)
    came = {f: r["image_id"] for f, r in zip(used, rows, strict=True) if r["status"] == "ok"}
    return table.to_pandas(), came


def _empty_pairs(scene: Scene) -> None:
    """No pair: images.parquet (of no photo) is written already; pairs.parquet of none."""
    write_table(schemas.MEGADEPTH_PAIRS.empty_table(), scene.pairs)


def _summary(
    source: BucketScene,
    per_model: list[dict[str, Any]],
    written: dict[str, int],
    failed_pairs: int,
    transferred: int,
) -> dict[str, Any]:
    collapsed = [m["model"] for m in per_model if m["collapsed"]]
    if collapsed:
        log.warning(
            "MegaScenes scene %d (%s): model(s) %s collapsed two sides into one surface; "
            "their cross-side pairs were left out, their other pairs kept",
            source.scene_id,
            source.category,
            ", ".join(collapsed),
        )
    return {
        "scene_id": source.scene_id,
        "category": source.category,
        "models": per_model,
        "collapsed_models": collapsed,
        "cross_side": sum(m["cross_side"] for m in per_model),
        "pairs_without_picture": failed_pairs,
        "bytes_fetched": transferred,
        **written,
    }
