"""flip: mirrored negatives, verified with the database's own settings."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from PIL import Image

from doppel_data.errors import UsageError
from doppel_data.stages.flip import runner as flip
from tests.helpers import (
    cli,
    refused,
    run_stage,
)


def test_flip_follows_the_databases_settings_and_refuses_an_explicit_other(
    mined_2048: Path, tmp_path: Path
) -> None:
    """Mined with --max-num-features 2048: flip without flags takes it from the database's
    stamp and makes the very pairs a flip with the flag repeated makes."""
    plain, repeated = tmp_path / "plain" / "c", tmp_path / "repeated" / "c"
    shutil.copytree(mined_2048, plain)
    shutil.copytree(mined_2048, repeated)
    a = pd.read_parquet(run_stage("flip", flip.FlipConfig(max_pairs=2), plain))
    b = pd.read_parquet(
        run_stage(
            "flip", flip.FlipConfig(max_pairs=2, max_num_features=2048, min_inliers=15), repeated
        )
    )
    assert len(a) > 0
    cols = ["image_a", "image_b", "flipped", "label", "verified"]
    pd.testing.assert_frame_equal(a[cols], b[cols])
    assert (abs(a["n_inliers"] - b["n_inliers"]) <= 2).all()  # RANSAC: seeded, a tolerance
    with pytest.raises(UsageError, match="--max-num-features 2048 \\(database\\) vs 8192"):
        run_stage("flip", flip.FlipConfig(max_pairs=2, max_num_features=8192), plain)
    with pytest.raises(UsageError, match="--min-inliers 15 \\(database\\) vs 30"):
        run_stage("flip", flip.FlipConfig(max_pairs=2, min_inliers=30), plain)


def test_flip_pairs_are_mirrored_negatives(synth_dataset: Path) -> None:
    mined = synth_dataset  # three mined synth scenes, flips in ta and tb
    pairs = pd.read_parquet(mined / "scenes" / "ta" / "flip" / "pairs.parquet")
    assert len(pairs) == 10 and (pairs["label"] == 0).all() and (pairs["source"] == "flip").all()
    images = pd.read_parquet(mined / "scenes" / "ta" / "flip" / "images.parquet").set_index(
        "image_id"
    )
    orig = pd.read_parquet(mined / "scenes" / "ta" / "images.parquet").set_index("image_id")
    for _, row in pairs.iterrows():
        flipped_id = row[f"image_{row['flipped']}"]
        assert flipped_id.endswith(":flip")
        src = np.asarray(
            Image.open(mined / "scenes" / "ta" / orig.loc[flipped_id[:-5], "local_path"])
        )
        mir = np.asarray(Image.open(mined / "scenes" / "ta" / images.loc[flipped_id, "local_path"]))
        assert np.abs(mir[:, ::-1].astype(int) - src).mean() < 3  # really mirrored (JPEG noise)
    assert (pairs["n_raw_matches"] > 0).any()


def test_stale_flip_is_refused(dataset: Path) -> None:
    """A flip made before the scene was filtered again is older than its inputs."""
    scene = dataset / "scenes" / "tb"
    suspicious = (scene / "suspicious.parquet").read_bytes()
    assert cli("filter", scene, "--knn-k", 2).returncode == 0
    assert (scene / "suspicious.parquet").read_bytes() != suspicious
    proc = cli(
        "split", "--scenes", "scenes", "--landmarks", "landmarks.csv", "--out", "m2", cwd=dataset
    )
    refused(proc, 2, "tb", "flip is older than the files it read", "doppel-data flip")
