"""The pycolmap calls of mine-pairs, and reading their results back from the database.

Seen on pycolmap 4.2.1: ``min_num_inliers`` also drops the raw matches of pairs below it (so
it is set to 0 here and our own threshold applies later); ``read_two_view_geometries`` leaves
out pairs with no inliers; image ids follow extraction order, so everything joins on names.
"""

from __future__ import annotations

import logging
import sqlite3
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import pycolmap

log = logging.getLogger(__name__)

RANSAC_SEED = 0


def quiet() -> None:
    """COLMAP logs every image at INFO; keep its warnings and errors."""
    pycolmap.logging.minloglevel = 1


def device(name: str) -> pycolmap.Device:
    """``--device``: auto uses CUDA when this pycolmap build has it."""
    from doppel_data.errors import UsageError

    devices = {"auto": pycolmap.Device.auto, "cpu": pycolmap.Device.cpu}
    devices["cuda"] = pycolmap.Device.cuda
    if name not in devices:
        raise UsageError(f"--device {name}: use auto, cpu or cuda")
    if name == "cuda" and not pycolmap.has_cuda:
        raise UsageError("--device cuda: this pycolmap build has no CUDA; use auto or cpu")
    return devices[name]


def extraction_options(
    max_image_size: int, max_num_features: int
) -> pycolmap.FeatureExtractionOptions:
    opts = pycolmap.FeatureExtractionOptions()
    opts.max_image_size = max_image_size
    opts.sift.max_num_features = max_num_features
    return opts


def verification_options() -> pycolmap.TwoViewGeometryOptions:
    opts = pycolmap.TwoViewGeometryOptions()
    opts.min_num_inliers = 0  # keep the raw matches of every pair; our threshold applies later
    opts.ransac.random_seed = RANSAC_SEED
    return opts


def existing_names(db_path: Path) -> set[str]:
    """Images whose features are in the database already."""
    if not db_path.exists():
        return set()
    query = "SELECT name FROM images JOIN keypoints USING (image_id)"
    return {r[0] for r in _sql(db_path, query)}


def extract(db_path: Path, image_dir: Path, names: list[str], opts, dev) -> None:
    """SIFT for the images not in the database yet."""
    if not names:
        return
    reader = pycolmap.ImageReaderOptions()
    pycolmap.extract_features(
        db_path, image_dir, image_names=names, camera_mode=pycolmap.CameraMode.PER_IMAGE,
        reader_options=reader, extraction_options=opts, device=dev,
    )  # fmt: skip


MAX_IMAGES = 2147483647  # COLMAP: pair_id = MAX_IMAGES * image_id1 + image_id2


def _sql(db_path: Path, query: str) -> list[tuple]:
    """COLMAP's database is documented SQLite: reading counts needs no blobs."""
    con = sqlite3.connect(f"file:{db_path}?mode=ro", uri=True)
    try:
        return con.execute(query).fetchall()
    finally:
        con.close()


def _names(db_path: Path) -> dict[int, str]:
    return dict(_sql(db_path, "SELECT image_id, name FROM images"))


def keypoint_counts(db_path: Path) -> dict[str, int]:
    """Image name -> number of keypoints."""
    query = "SELECT name, rows FROM images JOIN keypoints USING (image_id)"
    return dict(_sql(db_path, query))


def _split(pair_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return pair_ids // MAX_IMAGES, pair_ids % MAX_IMAGES


def matched_pairs(db_path: Path) -> set[tuple[str, str]]:
    """Name pairs (sorted) that were matched already, also those with no match at all."""
    names = _names(db_path)
    ids = np.array([r[0] for r in _sql(db_path, "SELECT pair_id FROM matches")], np.int64)
    a, b = _split(ids)
    return {
        tuple(sorted((names[i], names[j]))) for i, j in zip(a.tolist(), b.tolist(), strict=True)
    }


def match(db_path: Path, pairs: list[tuple[str, str]], max_num_features: int, dev) -> None:
    """Match and verify a list of name pairs (COLMAP skips pairs already in the database)."""
    if not pairs:
        return
    with tempfile.NamedTemporaryFile("w", suffix=".txt", delete=False) as f:
        f.write("".join(f"{a} {b}\n" for a, b in pairs))
        pair_file = f.name
    try:
        pairing = pycolmap.ImportedPairingOptions()
        pairing.match_list_path = pair_file
        matching = pycolmap.FeatureMatchingOptions()
        matching.max_num_matches = max(max_num_features, 1024) * 4
        pycolmap.match_image_pairs(
            db_path, matching_options=matching, pairing_options=pairing,
            verification_options=verification_options(), device=dev,
        )  # fmt: skip
    finally:
        Path(pair_file).unlink(missing_ok=True)


def read_pairs(db_path: Path) -> pd.DataFrame:
    """One row per pair with raw matches: names, keypoints, raw matches, inliers, config."""
    names = _names(db_path)
    n_kp = dict(_sql(db_path, "SELECT image_id, rows FROM keypoints"))
    raw = pd.DataFrame(_sql(db_path, "SELECT pair_id, rows FROM matches WHERE rows > 0"),
                       columns=["pair_id", "n_raw_matches"])  # fmt: skip
    geo = pd.DataFrame(_sql(db_path, "SELECT pair_id, rows, config FROM two_view_geometries"),
                       columns=["pair_id", "n_inliers", "config"])  # fmt: skip
    df = raw.merge(geo, on="pair_id", how="left")
    df["n_inliers"] = df["n_inliers"].fillna(0).astype(np.int64)
    configs = {
        c: pycolmap.TwoViewGeometryConfiguration(int(c)).name
        for c in df["config"].dropna().unique()
    }
    df["config"] = df["config"].map(configs).fillna("UNDEFINED")
    ia, ib = _split(df["pair_id"].to_numpy(np.int64))
    na, nb = pd.Series(ia).map(names), pd.Series(ib).map(names)
    ka, kb = pd.Series(ia).map(n_kp), pd.Series(ib).map(n_kp)
    swap = (na > nb).to_numpy()
    df["name_a"], df["name_b"] = np.where(swap, nb, na), np.where(swap, na, nb)
    df["n_kp_a"], df["n_kp_b"] = np.where(swap, kb, ka), np.where(swap, ka, kb)
    cols = ["name_a", "name_b", "n_kp_a", "n_kp_b", "n_raw_matches", "n_inliers", "config"]
    return df[cols]
