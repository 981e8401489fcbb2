"""Stage 2d, ``doppel-data geo-pairs``: pairs labelled by where the cameras stood and looked.

Reads the poses in ``images.parquet`` (``camera_lat``, ``camera_lon``, ``camera_heading``,
``camera_fov``; ``sequence`` and ``captured_at`` where a Mapillary import gave them), finds
the candidate pairs with the rule of :mod:`doppel_data.labels.poses` (a k-d tree: never all
pairs), matches only those with COLMAP under the project's verification settings (the
database is mine-pairs' one, keyed by its settings), and writes ``pairs.parquet`` with a row
for every candidate, 0 inliers where nothing matched, labelled by the rule: a negative that
verifies is a doppelganger, a positive that does not is reported and, like any unverified
pair, kept out of the sets by split. ``geo_pairs.parquet`` keeps each pair's distance, turn
and cone overlap; ``suspicious.parquet`` flags nothing (a pair's label is the cameras', not
an image's side). The rule and its parameters go in the marker.
"""

from __future__ import annotations

import dataclasses
import logging
from typing import Any

import numpy as np
import pandas as pd

from doppel_data import registry
from doppel_data.colmap.database import Database
from doppel_data.colmap.features import (
    extract_missing,
    match_missing,
    reject_unread,
    scene_images,
    use_database,
)
from doppel_data.errors import UsageError
from doppel_data.labels import decisions
from doppel_data.labels.poses import candidate_pairs
from doppel_data.scene import schemas
from doppel_data.scene.files import read_columns, write_frame
from doppel_data.scene.folder import Scene
from doppel_data.stages.geo_pairs.config import GeoPairsConfig

log = logging.getLogger(__name__)

POSE_COLUMNS = [
    "image_id",
    "local_path",
    "direction",
    "status",
    "camera_lat",
    "camera_lon",
    "camera_heading",
    "camera_fov",
    "captured_at",
    "sequence",
]
DEFAULT_FOV = 60.0  # a scene imported before fields of view were written


def run(config: GeoPairsConfig, scene: Scene) -> registry.Made:
    """Geo-pair one scene folder; returns ``pairs.parquet`` (the scene, on a dry run)."""
    poses = posed(scene, on_disk=not config.dry_run)
    rule = config.rule()
    found = candidate_pairs(poses, rule, config.min_gap)
    counts = _candidate_counts(found)
    settings = {"rule": "poses", **dataclasses.asdict(rule), "min_gap": config.min_gap}
    if config.dry_run:
        return registry.Made(scene.root, {**counts, **settings})
    if found.empty:
        log.warning(
            "%s: no two cameras make a candidate under the rule: an empty pairs.parquet",
            scene.name,
        )
    cand = pd.DataFrame(
        {
            "path_a": poses["local_path"].to_numpy()[found["a"]],
            "path_b": poses["local_path"].to_numpy()[found["b"]],
            "label": found["label"].to_numpy(),
        }
    )
    use_database(config, scene.database, owner=True)
    used = sorted(set(cand["path_a"]) | set(cand["path_b"]))
    extracted = extract_missing(config, scene.database, scene.root, used)
    _, rejected = reject_unread(poses[poses["local_path"].isin(used)], extracted)
    readable = cand["path_a"].isin(extracted) & cand["path_b"].isin(extracted)
    cand, found = cand[readable], found[readable.to_numpy()]
    if len(cand):
        todo = list(zip(cand["path_a"], cand["path_b"], strict=True))
        match_missing(config, scene.database, todo)
    review = decisions.read(scene)
    images = decisions.apply_images(scene.read_images(), review)
    pairs = pair_rows(scene.name, cand, Database(scene.database), images, config.min_inliers)
    natural = decisions.apply_pairs(pairs[schemas.PAIRS.names], review)
    write_frame(natural, schemas.PAIRS, scene.pairs)
    write_frame(_geometry(pairs, poses, found), schemas.GEO_PAIRS, scene.geo_pairs)
    write_frame(_no_verdicts(images, poses), schemas.SUSPICIOUS_WRITTEN, scene.suspicious)
    summary = {**counts, **_verified(scene.name, pairs), "rejected_images": rejected}
    return registry.Made(scene.pairs, {**summary, **settings, "review": review.counts()})


def posed(scene: Scene, *, on_disk: bool) -> pd.DataFrame:
    """The scene's photos with a position and a heading (one row per file), positions
    ``lat``/``lon``/``heading``/``fov``; how many have none is logged."""
    if not scene.images.is_file():
        raise UsageError(
            f"{scene.images} is missing: import-folder --poses, crawl or synth a scene first"
        )
    if on_disk:
        keep = set(scene_images(scene)["local_path"])
    frame = read_columns(scene.images, POSE_COLUMNS)
    frame = frame[frame["status"] == "ok"].drop_duplicates("local_path")
    if on_disk:
        frame = frame[frame["local_path"].isin(keep)]
    has = frame[["camera_lat", "camera_lon", "camera_heading"]].notna().all(axis=1)
    log.info(
        "%s: %d/%d photos have a position and heading; %d kept without (no geometry pair)",
        scene.name,
        int(has.sum()),
        len(frame),
        int((~has).sum()),
    )
    frame = frame[has].reset_index(drop=True)
    if len(frame) < 2:
        raise UsageError(
            f"{scene.root}: {len(frame)} photos with a position and heading; geo-pairs needs "
            "at least 2 (import-folder --poses FILE or --poses exif)"
        )
    fov = pd.to_numeric(frame["camera_fov"], errors="coerce").fillna(DEFAULT_FOV)
    return pd.DataFrame(
        {
            "image_id": frame["image_id"],
            "local_path": frame["local_path"],
            "lat": frame["camera_lat"].astype(float),
            "lon": frame["camera_lon"].astype(float),
            "heading": frame["camera_heading"].astype(float),
            "fov": fov.astype(float),
            "sequence": frame["sequence"].astype(object),
            "captured_at": pd.to_numeric(frame["captured_at"], errors="coerce"),
        }
    )


def pair_rows(
    scene: str, cand: pd.DataFrame, db: Database, images: pd.DataFrame, min_inliers: int
) -> pd.DataFrame:
    """A pairs.parquet row for every candidate: its counts from the database (0 where
    nothing matched), ordered by image id, its label the rule's."""
    by_path = images.drop_duplicates("local_path").set_index("local_path")
    out = _database_counts(cand, db)
    for end in ("a", "b"):
        out[f"image_{end}"] = out[f"path_{end}"].map(by_path["image_id"])
    swap = (out["image_a"] > out["image_b"]).to_numpy()
    for x, y in (("image_a", "image_b"), ("path_a", "path_b")):
        out.loc[swap, [x, y]] = out.loc[swap, [y, x]].to_numpy()
    n_kp = db.keypoint_counts()
    direction = by_path["direction"].astype(object).where(by_path["direction"].notna(), None)
    for end in ("a", "b"):
        out[f"n_kp_{end}"] = out[f"path_{end}"].map(n_kp).fillna(0).astype(np.int64)
        out[f"direction_{end}"] = out[f"path_{end}"].map(direction)
    out["label"] = out["label"].astype("Int8")
    out["verified"] = out["n_inliers"] >= min_inliers
    out["scene"] = scene
    out = out.sort_values(["image_a", "image_b"], kind="stable").reset_index(drop=True)
    return out[[*schemas.PAIRS.names, "path_a", "path_b"]]


def _database_counts(cand: pd.DataFrame, db: Database) -> pd.DataFrame:
    """Each candidate's raw matches, inliers and geometry from the database, by its two
    paths in the database's order (0 and UNDEFINED where nothing matched)."""
    first = cand["path_a"] < cand["path_b"]
    a = np.where(first, cand["path_a"], cand["path_b"])
    b = np.where(first, cand["path_b"], cand["path_a"])
    got = db.pairs().set_index(["name_a", "name_b"]).reindex(pd.MultiIndex.from_arrays([a, b]))
    return pd.DataFrame(
        {
            "path_a": a,
            "path_b": b,
            "n_raw_matches": got["n_raw_matches"].fillna(0).astype(np.int64).to_numpy(),
            "n_inliers": got["n_inliers"].fillna(0).astype(np.int64).to_numpy(),
            "config": got["config"].fillna("UNDEFINED").to_numpy(),
            "label": cand["label"].to_numpy(),
        }
    )


def _geometry(pairs: pd.DataFrame, poses: pd.DataFrame, found: pd.DataFrame) -> pd.DataFrame:
    """Each pair's distance, turn and cone overlap, for the report's map and the reader."""
    paths = poses["local_path"].to_numpy()
    geo = found.assign(path_a=paths[found["a"]], path_b=paths[found["b"]])
    flipped = geo.rename(columns={"path_a": "path_b", "path_b": "path_a"})
    geo = pd.concat([geo, flipped], ignore_index=True)
    out = pairs[["scene", "image_a", "image_b", "path_a", "path_b", "label"]].merge(
        geo[["path_a", "path_b", "distance", "turn", "overlap"]], on=["path_a", "path_b"]
    )
    return out[schemas.GEO_PAIRS.names]


def _no_verdicts(images: pd.DataFrame, poses: pd.DataFrame) -> pd.DataFrame:
    """suspicious.parquet with nothing flagged: a geo-pair's label is the cameras', not an
    image's side, so there is no mislabel to judge; review and split read it as judged."""
    judged = images[images["image_id"].isin(set(poses["image_id"]))].drop_duplicates("image_id")
    out = pd.DataFrame({"image_id": judged["image_id"].to_numpy()})
    for name in schemas.SUSPICIOUS_WRITTEN.names:
        if name not in out:
            out[name] = None
    out["direction"] = judged["direction"].to_numpy()
    out["neighbour_directions"] = out["neighbours"] = [[] for _ in range(len(out))]
    out["flagged"] = out["kept_by_geometry"] = False
    out["rule"] = "none (geo-pairs)"
    return out[schemas.SUSPICIOUS_WRITTEN.names]


def _candidate_counts(found: pd.DataFrame) -> dict[str, Any]:
    counts = {
        "candidates": len(found),
        "positive_candidates": int((found["label"] == 1).sum()),
        "negative_candidates": int((found["label"] == 0).sum()),
    }
    log.info(
        "%s candidate pairs: %s positives, %s negatives",
        f"{counts['candidates']:,}",
        f"{counts['positive_candidates']:,}",
        f"{counts['negative_candidates']:,}",
    )
    return counts


def _verified(scene: str, pairs: pd.DataFrame) -> dict[str, int]:
    """How many negatives verified (the hard ones) and how many positives did not."""
    pos, neg = pairs["label"] == 1, pairs["label"] == 0
    counts = {
        "verified": int(pairs["verified"].sum()),
        "positives": int((pos & pairs["verified"]).sum()),
        "negatives": int((neg & pairs["verified"]).sum()),
        "hard_negatives": int((neg & pairs["verified"]).sum()),
        "positives_unverified": int((pos & ~pairs["verified"]).sum()),
    }
    log.info(
        "%s: %d negatives verify (doppelgangers: the hard ones), %d positives do not (kept out "
        "of the sets by split)",
        scene,
        counts["hard_negatives"],
        counts["positives_unverified"],
    )
    return counts
