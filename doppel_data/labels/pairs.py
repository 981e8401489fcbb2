"""``pairs.parquet`` rows from a COLMAP database's pairs: one rule for every stage that
writes them (mine-pairs from its own matching, megascenes from a published database)."""

from __future__ import annotations

import pandas as pd

from doppel_data.labels.directions import pair_label
from doppel_data.scene import schemas


def label_pairs(
    scene: str, raw: pd.DataFrame, ids: pd.Series, directions: pd.Series, min_inliers: int
) -> pd.DataFrame:
    """The database's pairs (:meth:`doppel_data.colmap.database.Database.pairs`) between
    images that ``ids`` maps (database name -> image id), ordered by image id, labelled by
    ``directions`` (name -> direction) and verified at ``min_inliers``. Names that map to
    one photo (a file under two subcategories) give one pair, the one with most inliers (then
    most raw matches). The pair evidence columns (``schemas.PAIR_EVIDENCE``) are kept where
    ``raw`` has them: they are symmetric in the two images."""
    dirs = directions.astype(object).where(directions.notna(), None)
    raw = raw[raw["name_a"].isin(ids.index) & raw["name_b"].isin(ids.index)].copy()
    raw["image_a"], raw["image_b"] = raw["name_a"].map(ids), raw["name_b"].map(ids)
    raw = raw[raw["image_a"] != raw["image_b"]]
    swap = raw["image_a"] > raw["image_b"]
    for x, y in (("image_a", "image_b"), ("n_kp_a", "n_kp_b"), ("name_a", "name_b")):
        raw.loc[swap, [x, y]] = raw.loc[swap, [y, x]].to_numpy()
    raw["direction_a"], raw["direction_b"] = raw["name_a"].map(dirs), raw["name_b"].map(dirs)
    raw["label"] = [
        pair_label(a, b) for a, b in zip(raw["direction_a"], raw["direction_b"], strict=True)
    ]
    raw["label"] = raw["label"].astype("Int8")
    raw["verified"] = raw["n_inliers"] >= min_inliers
    raw["scene"] = scene
    order = ["image_a", "image_b", "n_inliers", "n_raw_matches"]
    raw = raw.sort_values(order, ascending=[True, True, False, False], kind="stable")
    raw = raw.drop_duplicates(["image_a", "image_b"])
    evidence = [c for c in schemas.PAIR_EVIDENCE.names if c in raw.columns]
    return raw[[*schemas.PAIRS.names, *evidence]].reset_index(drop=True)
