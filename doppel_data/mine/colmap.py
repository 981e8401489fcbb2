"""The pycolmap calls of mine-pairs, and reading their results back from the database.

Seen on pycolmap 4.2.1: ``min_num_inliers`` also drops the raw matches of pairs below it (so
it is set to 0 here and our own threshold applies later); ``read_two_view_geometries`` leaves
out pairs with no inliers; image ids follow extraction order, so everything joins on names.
"""

from __future__ import annotations

import logging
import tempfile
from pathlib import Path

import pandas as pd
import pycolmap

log = logging.getLogger(__name__)

RANSAC_SEED = 0


def quiet() -> None:
    """COLMAP logs every image at INFO; keep its warnings and errors."""
    pycolmap.logging.minloglevel = 1


def device(name: str) -> pycolmap.Device:
    if name == "cuda" and not pycolmap.has_cuda:
        from doppel_data.errors import UsageError

        raise UsageError("--device cuda: this pycolmap build has no CUDA; use auto or cpu")
    return {"auto": pycolmap.Device.auto, "cpu": pycolmap.Device.cpu, "cuda": pycolmap.Device.cuda}[
        name
    ]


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
    if not db_path.exists():
        return set()
    db = pycolmap.Database.open(db_path)
    try:
        return {im.name for im in db.read_all_images() if db.exists_keypoints(im.image_id)}
    finally:
        db.close()


def extract(db_path: Path, image_dir: Path, names: list[str], opts, dev) -> None:
    """SIFT for the images not in the database yet."""
    if not names:
        return
    reader = pycolmap.ImageReaderOptions()
    pycolmap.extract_features(
        db_path, image_dir, image_names=names, camera_mode=pycolmap.CameraMode.PER_IMAGE,
        reader_options=reader, extraction_options=opts, device=dev,
    )  # fmt: skip


def matched_pairs(db_path: Path) -> set[tuple[str, str]]:
    """Name pairs (sorted) that already have a matches row."""
    db = pycolmap.Database.open(db_path)
    try:
        names = {im.image_id: im.name for im in db.read_all_images()}
        pair_ids, _ = db.read_num_matches()
        out = set()
        for pid in pair_ids:
            a, b = pycolmap.pair_id_to_image_pair(pid)
            out.add(tuple(sorted((names[a], names[b]))))
        return out
    finally:
        db.close()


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
    db = pycolmap.Database.open(db_path)
    try:
        images = {im.image_id: im.name for im in db.read_all_images()}
        n_kp = {iid: db.num_keypoints_for_image(iid) for iid in images}
        pair_ids, n_raw = db.read_num_matches()
        geo_ids, geos = db.read_two_view_geometries()
    finally:
        db.close()
    geometry = {
        pid: (len(g.inlier_matches), pycolmap.TwoViewGeometryConfiguration(g.config).name)
        for pid, g in zip(geo_ids, geos, strict=True)
    }
    rows = []
    for pid, raw in zip(pair_ids, n_raw, strict=True):
        if raw == 0:
            continue
        ia, ib = pycolmap.pair_id_to_image_pair(pid)
        a, b = images[ia], images[ib]
        ka, kb = n_kp[ia], n_kp[ib]
        if a > b:
            a, b, ka, kb = b, a, kb, ka
        inliers, config = geometry.get(pid, (0, "UNDEFINED"))
        rows.append((a, b, ka, kb, raw, inliers, config))
    cols = ["name_a", "name_b", "n_kp_a", "n_kp_b", "n_raw_matches", "n_inliers", "config"]
    return pd.DataFrame(rows, columns=cols)
