"""The COLMAP library: databases keyed by their settings, one reader, refusals that name flags."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from doppel_data.colmap.database import Database, pair_id
from doppel_data.errors import UsageError
from doppel_data.scene.folder import Scene
from doppel_data.stages.flip import runner as flip
from doppel_data.stages.mine_pairs import runner as mine
from doppel_data.stages.mine_pairs.filter import run as run_filter
from doppel_data.stages.sources import synth


@pytest.fixture(scope="module")
def mined(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("colmap")
    scene = synth.run(
        synth.SynthConfig(scene="c", seed=2, views=3, mislabel=1, difficulty=0.0), out
    )
    mine.run(mine.MineConfig(max_num_features=2048), scene)
    return scene


def test_other_settings_extract_again_into_a_database_of_their_own(
    mined: Path, tmp_path: Path
) -> None:
    scene = Scene(tmp_path / "c")
    shutil.copytree(mined, scene.root)
    before = Database(scene.database).keypoint_counts()
    mine.run(mine.MineConfig(max_num_features=256), scene)
    after = Database(scene.database).keypoint_counts()
    # extracted again: no image has more features (SIFT may exceed the cap a little, as
    # one keypoint can carry two orientations)
    assert set(after) == set(before) and all(after[k] <= before[k] for k in before)
    assert sum(after.values()) < 0.8 * sum(before.values())
    assert Database(scene.database).stamp()["settings"]["max_num_features"] == 256
    kept = list(scene.colmap_dir.glob("database-*.db"))
    assert len(kept) == 1  # the 2048 one, kept aside
    # going back takes the old database back: nothing is extracted twice
    mine.run(mine.MineConfig(max_num_features=2048), scene)
    assert Database(scene.database).keypoint_counts() == before


def test_flip_follows_the_databases_settings_and_refuses_an_explicit_other(
    mined: Path, tmp_path: Path
) -> None:
    """Mined with --max-num-features 2048: flip without flags takes it from the database's
    stamp and makes the very pairs a flip with the flag repeated makes."""
    plain, repeated = tmp_path / "plain" / "c", tmp_path / "repeated" / "c"
    shutil.copytree(mined, plain)
    shutil.copytree(mined, repeated)
    a = pd.read_parquet(flip.run(flip.FlipConfig(max_pairs=2), plain))
    b = pd.read_parquet(
        flip.run(flip.FlipConfig(max_pairs=2, max_num_features=2048, min_inliers=15), repeated)
    )
    assert len(a) > 0
    cols = ["image_a", "image_b", "flipped", "label", "verified"]
    pd.testing.assert_frame_equal(a[cols], b[cols])
    assert (abs(a["n_inliers"] - b["n_inliers"]) <= 2).all()  # RANSAC: seeded, a tolerance
    with pytest.raises(UsageError, match="--max-num-features 2048 \\(database\\) vs 8192"):
        flip.run(flip.FlipConfig(max_pairs=2, max_num_features=8192), plain)
    with pytest.raises(UsageError, match="--min-inliers 15 \\(database\\) vs 30"):
        flip.run(flip.FlipConfig(max_pairs=2, min_inliers=30), plain)


def test_reader_inlier_points_follow_pair_order(mined: Path) -> None:
    db = Database(Scene(mined).database)
    pairs = db.pairs()
    row = pairs.sort_values("n_inliers").iloc[-1]
    ab = db.inlier_points(row["name_a"], row["name_b"])
    ba = db.inlier_points(row["name_b"], row["name_a"])
    assert ab is not None and len(ab[0]) == row["n_inliers"]
    np.testing.assert_array_equal(ab[0], ba[1])
    ids = db.image_ids()
    assert pair_id(ids[row["name_a"]], ids[row["name_b"]]) == pair_id(
        ids[row["name_b"]], ids[row["name_a"]]
    )
    assert db.descriptors(row["name_a"]).shape == (db.keypoint_counts()[row["name_a"]], 128)


def test_filter_writes_only_its_own_file_and_readers_see_its_votes(
    mined: Path, tmp_path: Path
) -> None:
    scene = Scene(tmp_path / "c")
    shutil.copytree(mined, scene.root)
    pairs_bytes = scene.pairs.read_bytes()
    flagged = scene.flagged()
    assert flagged and scene.read_pairs()["suspicious"].any()
    run_filter(mine.MineConfig(min_neighbours=10_000), scene)  # nobody is judged
    assert scene.pairs.read_bytes() == pairs_bytes
    assert scene.flagged() == set() and not scene.read_pairs()["suspicious"].any()
    assert "suspicious" not in pd.read_parquet(scene.pairs).columns
