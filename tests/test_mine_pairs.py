"""mine-pairs and the KNN filter on synthetic scenes, real photos and generated graphs."""

from __future__ import annotations

import json
import os
import shutil
import sqlite3
import subprocess
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from doppel_data.colmap import features as colmap
from doppel_data.errors import UsageError
from doppel_data.scene import markers, schemas
from doppel_data.scene.folder import Scene
from doppel_data.stages.mine_pairs import runner as mine
from doppel_data.stages.sources import import_folder, synth
from tests.conftest import W
from tests.helpers import (
    ENV,
    cli,
    command,
    refused,
    run_stage,
)


@pytest.fixture
def mined(mined_scene: Path) -> Path:
    return mined_scene


def test_positives_and_hard_negatives_verify(mined: Path) -> None:
    pairs = Scene(mined).read_pairs()
    images = pd.read_parquet(mined / "images.parquet").set_index("image_id")
    truth = images["true_direction"]
    same = pairs["image_a"].map(truth) == pairs["image_b"].map(truth)
    assert (pairs.loc[same, "verified"]).mean() > 0.9  # same facade: overlap everywhere
    # opposite facades share the frieze: they match, and enter as hard negatives
    assert pairs.loc[~same, "verified"].mean() > 0.5
    clean = pairs[~pairs["suspicious"] & pairs["verified"]]
    assert (clean["label"] == 0).sum() > 0 and (clean["label"] == 1).sum() > 0
    assert (
        pairs.loc[same & ~pairs["suspicious"], "n_inliers"].median()
        > pairs.loc[~same & ~pairs["suspicious"], "n_inliers"].median()
    )
    assert (pairs["image_a"] < pairs["image_b"]).all()
    assert (pairs["n_raw_matches"] >= pairs["n_inliers"]).all() and (
        pairs["n_raw_matches"] > 0
    ).all()


def test_rerun_extracts_and_matches_nothing_new_images_only_once(
    mined: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    scene = tmp_path / "arch"
    shutil.copytree(mined, scene)
    calls: dict[str, list] = {"extract": [], "match": []}
    real_extract, real_match = colmap.extract, colmap.match
    monkeypatch.setattr(
        colmap,
        "extract",
        lambda db, d, names, *a: (calls["extract"].append(names), real_extract(db, d, names, *a)),
    )
    monkeypatch.setattr(
        colmap,
        "match",
        lambda db, pairs, *a: (calls["match"].append(pairs), real_match(db, pairs, *a)),
    )
    before = pd.read_parquet(scene / "pairs.parquet")
    run_stage("mine-pairs", mine.MineConfig(), scene)
    assert calls == {"extract": [[]], "match": [[]]}
    pd.testing.assert_frame_equal(before, pd.read_parquet(scene / "pairs.parquet"))
    # a later crawl adds two images: only they are extracted, only their pairs matched
    extra = run_stage(
        "synth", synth.SynthConfig(scene="more", seed=1, views=1, difficulty=0.0, width=W), tmp_path
    )
    images = pd.read_parquet(scene / "images.parquet")
    new = pd.read_parquet(extra / "images.parquet")
    for rel in new["local_path"]:
        shutil.copy(extra / rel, scene / rel)
    pd.concat([images, new]).to_parquet(scene / "images.parquet")
    calls["extract"].clear()
    calls["match"].clear()
    run_stage("mine-pairs", mine.MineConfig(), scene)
    assert sorted(calls["extract"][0]) == sorted(new["local_path"])
    assert len(calls["match"][0]) == 2 * 12 + 1
    assert all(set(p) & set(new["local_path"]) for p in calls["match"][0])


def test_corrupt_image_is_recorded_not_fatal(mined: Path, tmp_path: Path) -> None:
    scene = tmp_path / "arch"
    shutil.copytree(mined, scene, ignore=shutil.ignore_patterns("colmap"))
    images = pd.read_parquet(scene / "images.parquet")
    bad = scene / images["local_path"].iloc[0]
    bad.write_bytes(bad.read_bytes()[:500])
    run_stage("mine-pairs", mine.MineConfig(), scene)
    done = markers.read(scene, "mine-pairs")["summary"]
    assert done["rejected_images"][0]["image_id"] == images["image_id"].iloc[0]
    pairs = pd.read_parquet(scene / "pairs.parquet")
    assert images["image_id"].iloc[0] not in set(pairs["image_a"]) | set(pairs["image_b"])


def test_empty_scene_is_a_clear_error(tmp_path: Path) -> None:
    scene = run_stage(
        "synth", synth.SynthConfig(scene="s", seed=0, views=1, difficulty=0.0), tmp_path
    )
    images = pd.read_parquet(scene / "images.parquet")
    images.iloc[:0].to_parquet(scene / "images.parquet")
    with pytest.raises(UsageError, match="usable images"):
        run_stage("mine-pairs", mine.MineConfig(), scene)


@pytest.mark.slow
def test_real_photos_of_one_building_verify(shared_data: Path, tmp_path: Path) -> None:
    root = tmp_path / "tree"
    (root / "front").mkdir(parents=True)
    for photo in sorted((shared_data / "sacre_coeur").glob("*.jpg")):
        shutil.copy(photo, root / "front" / photo.name)
    scene = run_stage("import-folder", import_folder.ImportConfig(root=root, scene="sc"), tmp_path)
    pairs = pd.read_parquet(run_stage("mine-pairs", mine.MineConfig(), scene))
    assert len(pairs) >= 40 and pairs["verified"].sum() >= 40  # about 44/45 seen at 1024 px
    assert (pairs.loc[pairs["verified"], "label"] == 1).all()


@pytest.mark.slow
def test_retrieval_recovers_most_verified_pairs(tmp_path: Path) -> None:
    # four unrelated buildings: each image overlaps 7 others, as in a sparse real scene
    cfg = synth.SynthConfig(scene="big", seed=4, views=4, buildings=4, difficulty=0.0, width=W)
    scene = run_stage("synth", cfg, tmp_path / "x")
    exhaustive = pd.read_parquet(
        run_stage("mine-pairs", mine.MineConfig(max_num_features=2048), scene)
    )
    other = tmp_path / "y" / "big"
    shutil.copytree(scene, other, ignore=shutil.ignore_patterns("colmap", "*.parquet"))
    shutil.copy(scene / "images.parquet", other / "images.parquet")
    config = mine.MineConfig(max_num_features=2048, exhaustive_max=10, k=8)
    retrieved = pd.read_parquet(run_stage("mine-pairs", config, other))
    n = 32
    assert len(retrieved) < 0.5 * n * (n - 1) / 2  # far fewer pairs matched than exhaustive
    key = ["image_a", "image_b"]
    want = exhaustive.loc[exhaustive["verified"], key]
    got = retrieved.loc[retrieved["verified"], key]
    assert len(want.merge(got, on=key)) / len(want) > 0.9


def test_fixed_ransac_seed_gives_stable_inlier_counts(mined: Path, tmp_path: Path) -> None:
    scene = tmp_path / "arch"
    shutil.copytree(mined, scene, ignore=shutil.ignore_patterns("colmap"))
    again = pd.read_parquet(run_stage("mine-pairs", mine.MineConfig(), scene)).set_index(
        ["image_a", "image_b"]
    )
    first = pd.read_parquet(mined / "pairs.parquet").set_index(["image_a", "image_b"])
    diff = (again["n_inliers"] - first["n_inliers"]).abs()
    # COLMAP's verifier threads draw from per-thread generators, so now and then one pair lands
    # on another model (H instead of F) with another inlier count: allow one pair in 30 to
    assert (diff <= 0.05 * first["n_inliers"] + 2).mean() >= 0.97
    assert (again["n_raw_matches"] == first["n_raw_matches"]).mean() > 0.9


def test_cli_import_folder_mine_and_filter(shared_data: Path, tmp_path: Path) -> None:
    import subprocess

    root = tmp_path / "tree"
    for folder, photos in (("North facade", ["DSC_0410.JPG"]), ("Façade sud", ["DSC_0411.JPG"])):
        (root / folder).mkdir(parents=True)
        for name in photos:
            shutil.copy(shared_data / "lightglue" / name, root / folder / name)
    (root / "North facade" / "broken.jpg").write_bytes(b"\xff\xd8 not a jpeg")
    run = command()
    args = ["import-folder", str(root), "--scene", "own", "--out", str(tmp_path)]
    out = subprocess.run([*run, *args], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    images = pd.read_parquet(tmp_path / "own" / "images.parquet").set_index("title")
    assert images.loc["North facade/DSC_0410.JPG", "direction"] == "north"
    assert images.loc["Façade sud/DSC_0411.JPG", "direction"] == "south"
    assert images.loc["North facade/broken.jpg", "status"] == "failed"
    # at 640 px and 2048 features (not 1024 and 8192) the two photos still make their pair
    mine_args = ["--max-image-size", "640", "--max-num-features", "2048"]
    out = subprocess.run(
        [*run, "mine-pairs", str(tmp_path / "own"), *mine_args], capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    pairs = pd.read_parquet(tmp_path / "own" / "pairs.parquet")
    assert len(pairs) == 1 and pairs["label"].iloc[0] == 0
    out = subprocess.run(
        [*run, "filter", str(tmp_path / "own"), "--knn-k", "3"], capture_output=True, text=True
    )
    assert out.returncode == 0 and (tmp_path / "own" / "suspicious.parquet").exists()
    out = subprocess.run(
        [*run, "mine-pairs", str(tmp_path / "nowhere")], capture_output=True, text=True
    )
    assert out.returncode == 2 and "Traceback" not in out.stderr


def test_pairs_mined_elsewhere_are_adopted_and_split(mined_scene: Path, tmp_path: Path) -> None:
    """A scene with only images.parquet, its images and a hand-written pairs.parquet (as from
    hloc): adopt checks and filters it, split takes it, and a later edit of either file is
    caught."""
    import subprocess

    from doppel_data.scene.files import write_frame

    cli = command()
    scene = tmp_path / "scenes" / "ext"
    scene.mkdir(parents=True)
    shutil.copytree(mined_scene / "images", scene / "images")
    shutil.copy(mined_scene / "images.parquet", scene / "images.parquet")
    mined = pd.read_parquet(mined_scene / "pairs.parquet")
    by_hand = mined.assign(scene="ext", config="hloc")[list(schemas.PAIRS.names)]
    write_frame(by_hand, schemas.PAIRS, scene / "pairs.parquet")
    lm = tmp_path / "lm.csv"
    lm.write_text("scene,category,split\next,synth:1,train\n")
    split = [*cli, "split", "--scenes", str(tmp_path / "scenes"), "--landmarks", str(lm)]
    refused = subprocess.run(
        [*split, "--out", str(tmp_path / "m0")], capture_output=True, text=True
    )
    assert refused.returncode == 2 and "mine-pairs did not finish" in refused.stderr
    proc = subprocess.run(
        [*cli, "adopt", str(scene), "--source", "hloc sp+lg"], capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    assert (scene / "suspicious.parquet").is_file()
    assert (
        json.loads((scene / ".doppel" / "adopt.json").read_text())["summary"]["source"]
        == "hloc sp+lg"
    )
    proc = subprocess.run([*split, "--out", str(tmp_path / "m")], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    train = pd.read_parquet(tmp_path / "m" / "train.parquet")
    assert len(train) > 0 and set(train["scene"]) == {"ext"}
    # a later edit of the pairs is caught, as for a mined scene
    edited = by_hand.assign(n_inliers=by_hand["n_inliers"] + 1)
    write_frame(edited, schemas.PAIRS, scene / "pairs.parquet")
    proc = subprocess.run([*split, "--out", str(tmp_path / "m2")], capture_output=True, text=True)
    assert proc.returncode == 2 and "adopt is older than the files it read" in proc.stderr
    # a label its directions do not give: one line, exit 2
    flipped = by_hand.assign(label=(1 - by_hand["label"]).astype("int8"))
    write_frame(flipped, schemas.PAIRS, scene / "pairs.parquet")
    proc = subprocess.run([*cli, "adopt", str(scene)], capture_output=True, text=True)
    assert proc.returncode == 2 and "have a label their directions do not give" in proc.stderr
    assert "Traceback" not in proc.stderr


FAST_ENV = {**os.environ, **ENV}


def test_killed_mining_is_not_taken_as_mined(dataset: Path) -> None:
    """mine-pairs killed after it started leaves no marker: split and flip refuse the scene,
    naming the command, even though an older pairs.parquet is still there."""
    scene = dataset / "scenes" / "ta"
    marker = markers.marker_path(scene, "mine-pairs")
    assert marker.is_file() and (scene / "pairs.parquet").is_file()
    proc = subprocess.Popen(
        command("mine-pairs", str(scene), "--max-num-features", "1024"),
        env=FAST_ENV,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 60
    while marker.exists() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.02)
    proc.kill()
    proc.wait()
    assert not marker.exists()
    proc = cli(
        "split", "--scenes", "scenes", "--landmarks", "landmarks.csv", "--out", "m2", cwd=dataset
    )
    refused(proc, 2, "ta", "mine-pairs did not finish", "doppel-data mine-pairs")
    refused(cli("flip", scene), 2, "mine-pairs did not finish")
    proc = cli(
        "split",
        "--scenes",
        "scenes",
        "--landmarks",
        "landmarks.csv",
        "--out",
        "m3",
        "--skip-unfinished",
        cwd=dataset,
    )
    assert proc.returncode == 0, proc.stderr
    assert "ta" not in set(pd.read_parquet(dataset / "m3" / "train_flip.parquet")["scene"])


def test_two_mine_pairs_on_one_scene(dataset: Path) -> None:
    """The second is refused at once, naming the first; the first ends as if alone."""
    scene = dataset / "scenes" / "te"
    lock = scene / ".doppel" / "lock"
    first = subprocess.Popen(
        command("mine-pairs", str(scene), "--max-num-features", "1024"),
        env=FAST_ENV,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 60
    while not (lock.is_file() and lock.read_text()) and time.monotonic() < deadline:
        time.sleep(0.02)
    second = cli("mine-pairs", scene, "--max-num-features", 1024)
    refused(second, 2, f"pid {first.pid}", "mine-pairs", "--wait")
    _, err = first.communicate(timeout=300)
    assert first.returncode == 0, err
    with sqlite3.connect(scene / "colmap" / "database.db") as db:
        cameras = db.execute("SELECT COUNT(*) FROM cameras").fetchone()[0]
        images = db.execute("SELECT COUNT(*) FROM images").fetchone()[0]
    assert cameras <= images
    assert markers.read(scene, "mine-pairs") is not None


def test_block_top_k_equals_the_dense_top_k() -> None:
    from doppel_data.stages.mine_pairs import retrieval

    rng = np.random.default_rng(3)
    v = rng.normal(size=(2500, 16)).astype(np.float32)  # more rows than one block
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    got = {tuple(p) for p in retrieval.top_k(v, 7).tolist()}
    sim = v @ v.T
    np.fill_diagonal(sim, -np.inf)
    nearest = np.argsort(-sim, axis=1)[:, :7]
    want = {(min(i, j), max(i, j)) for i in range(len(v)) for j in nearest[i]}
    assert got == want


def test_matching_resumes_from_the_candidates_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    import logging
    import sqlite3

    from doppel_data.scene import markers
    from doppel_data.stages.mine_pairs import retrieval
    from doppel_data.stages.mine_pairs import runner as mine
    from doppel_data.stages.sources import synth

    cfg = synth.SynthConfig(scene="big", seed=4, views=3, buildings=3, difficulty=0.0, width=320)
    scene = run_stage("synth", cfg, tmp_path)
    config = mine.MineConfig(max_num_features=1024, exhaustive_max=10, k=5)
    first = pd.read_parquet(run_stage("mine-pairs", config, scene))
    files = list((scene / "colmap").glob("candidates-*.txt"))
    assert len(files) == 1
    lines = files[0].read_text().splitlines()
    assert len(lines) == markers.read(scene, "mine-pairs")["summary"]["candidate_pairs"]
    assert len(lines) < 18 * 17 / 2  # retrieval, not every pair
    # a crash halfway through matching: the database lost half its pairs
    con = sqlite3.connect(scene / "colmap" / "database.db")
    ids = [r[0] for r in con.execute("SELECT pair_id FROM matches ORDER BY pair_id")]
    gone = ids[::2]
    con.executemany("DELETE FROM matches WHERE pair_id = ?", [(i,) for i in gone])
    con.executemany("DELETE FROM two_view_geometries WHERE pair_id = ?", [(i,) for i in gone])
    con.commit()
    con.close()

    def no_retrieval(*args: object, **kwargs: object) -> None:
        raise AssertionError("retrieval ran again: the candidates file was not used")

    monkeypatch.setattr(retrieval, "candidate_pairs", no_retrieval)
    with caplog.at_level(logging.INFO):
        again = pd.read_parquet(run_stage("mine-pairs", config, scene))
    text = caplog.text
    assert "written by an earlier run" in text
    assert f"matching {len(gone):,}/{len(lines):,} candidate pairs" in text
    key = ["image_a", "image_b"]
    both = first.merge(again, on=key, suffixes=("", "_again"))
    assert len(both) == len(first) == len(again)
    assert (both["n_raw_matches"] == both["n_raw_matches_again"]).mean() > 0.9
    # other settings choose other candidates: a new file replaces the old one
    monkeypatch.undo()
    run_stage("mine-pairs", mine.MineConfig(max_num_features=1024, exhaustive_max=10, k=3), scene)
    files_now = list((scene / "colmap").glob("candidates-*.txt"))
    assert len(files_now) == 1 and files_now != files


def test_device_cuda_without_a_cuda_build_says_how_to_install_it(tmp_path: Path) -> None:
    import pycolmap

    from doppel_data.stages.sources import synth

    if pycolmap.has_cuda:
        pytest.skip("this pycolmap is a CUDA build")
    scene = run_stage(
        "synth", synth.SynthConfig(scene="s", seed=0, views=1, difficulty=0.0), tmp_path
    )
    cmd = command("mine-pairs", str(scene), "--device", "cuda")
    out = subprocess.run(cmd, capture_output=True, text=True)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert "pycolmap-cuda12" in out.stderr and "docs/scale.md" in out.stderr
