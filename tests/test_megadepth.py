"""megadepth on a real reconstruction made from ../shared/data and on pycolmap's synthetic one."""

from __future__ import annotations

import itertools
import shutil
from pathlib import Path

import pandas as pd
import pycolmap
import pytest

from doppel_data.colmap import options as colmap
from doppel_data.colmap.models import overlaps, read_tracks
from doppel_data.errors import UsageError
from doppel_data.stages.megadepth import runner as megadepth
from tests.helpers import run_stage


def brute_force(rec: pycolmap.Reconstruction) -> dict[tuple[str, str], float]:
    """Every co-visible pair's overlap by set intersection of the points each image sees."""
    seen: dict[str, set[int]] = {rec.images[i].name: set() for i in rec.images}
    for pid, point in rec.points3D.items():
        for el in point.track.elements:
            seen[rec.images[el.image_id].name].add(pid)
    out = {}
    for a, b in itertools.combinations(sorted(seen), 2):
        shared = len(seen[a] & seen[b])
        if shared:
            out[a, b] = min(shared / len(seen[a]), shared / len(seen[b]))
    return out


def check_overlaps(model: Path) -> pd.DataFrame:
    """Every pair's overlap, read by the project's reader, equals the brute force on what
    pycolmap reads of the same files."""
    ov = overlaps(read_tracks(model))
    ends = zip(ov.name_a, ov.name_b, ov.overlap, strict=True)
    got = {tuple(sorted((a, b))): o for a, b, o in ends}
    expected = brute_force(pycolmap.Reconstruction(model))
    assert len(ov) > 0 and got.keys() == expected.keys()
    assert all(got[k] == pytest.approx(v, abs=1e-12) for k, v in expected.items())
    return ov


def test_overlaps_on_pycolmap_synthetic_dataset(tmp_path: Path) -> None:
    options = pycolmap.SyntheticDatasetOptions()
    options.num_points3D = 300
    pycolmap.synthesize_dataset(options).write(tmp_path)
    check_overlaps(tmp_path)


@pytest.fixture(scope="module")
def megadepth_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    shared = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "sacre_coeur"
    if not shared.is_dir():
        pytest.skip("../shared/data is not there")
    root = tmp_path_factory.mktemp("md") / "MegaDepth_v1_SfM"
    scene = root / "sacre_coeur"
    shutil.copytree(shared, scene / "images")
    work = scene.parent.parent / "work"
    work.mkdir()
    colmap.quiet()
    opts = colmap.extraction_options(colmap.ColmapConfig(max_num_features=4096))
    pycolmap.extract_features(work / "db.db", scene / "images", extraction_options=opts)
    pycolmap.match_exhaustive(work / "db.db")
    models = pycolmap.incremental_mapping(work / "db.db", scene / "images", work / "sparse")
    model_dir = scene / "sparse" / "manhattan" / "0"
    model_dir.mkdir(parents=True)
    max(models.values(), key=lambda r: r.num_images()).write(model_dir)
    return root.parent


@pytest.mark.slow
def test_megadepth_pairs_from_a_real_reconstruction(megadepth_root: Path, tmp_path: Path) -> None:
    model = megadepth_root / "MegaDepth_v1_SfM" / "sacre_coeur" / "sparse" / "manhattan" / "0"
    assert pycolmap.Reconstruction(model).num_images() >= 8
    check_overlaps(model)
    config = megadepth.MegaDepthConfig(folder=megadepth_root, overlap=(0.05, 0.9), max_pairs=8)
    run_stage("megadepth", config, tmp_path)
    pairs = pd.read_parquet(tmp_path / "sacre_coeur" / "pairs.parquet")
    pos, neg = pairs[pairs["label"] == 1], pairs[pairs["label"] == 0]
    assert len(pos) == len(neg) == 8 and (pairs["source"] == "megadepth").all()
    assert pos["overlap"].between(0.05, 0.9).all() and pos["verified"].mean() > 0.8
    assert neg["flipped"].isin(["a", "b"]).all()
    assert (neg["image_a"].str.endswith(":flip") | neg["image_b"].str.endswith(":flip")).all()
    assert pos["n_inliers"].median() > neg["n_inliers"].median()
    # a test landmark is left out on request
    run_stage(
        "megadepth",
        megadepth.MegaDepthConfig(folder=megadepth_root, exclude=["sacre_coeur"]),
        tmp_path / "x",
    )
    assert not (tmp_path / "x" / "sacre_coeur").exists()


def test_no_model_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="no COLMAP model"):
        run_stage("megadepth", megadepth.MegaDepthConfig(folder=tmp_path), tmp_path / "out")


def test_layouts_are_found(tmp_path: Path) -> None:
    for model in (
        "MegaDepth_v1_SfM/0001/sparse/manhattan/0",
        "MegaDepth_v1_SfM/0001/sparse/manhattan/1",
        "Undistorted_SfM/0015/sparse",
        "plain/sparse/0",
    ):
        (tmp_path / model).mkdir(parents=True)
        (tmp_path / model / "images.bin").write_bytes(b"")
    for images in ("MegaDepth_v1_SfM/0001", "Undistorted_SfM/0015", "plain"):
        (tmp_path / images / "images").mkdir()
    found = [
        (scene, model.relative_to(tmp_path).as_posix())
        for scene, model, _ in megadepth.find_models(tmp_path)
    ]
    assert found == [
        ("0001", "MegaDepth_v1_SfM/0001/sparse/manhattan/0"),
        ("0001", "MegaDepth_v1_SfM/0001/sparse/manhattan/1"),
        ("0015", "Undistorted_SfM/0015/sparse"),
        ("plain", "plain/sparse/0"),
    ]


@pytest.mark.slow
def test_a_killed_run_over_many_scenes_resumes_scene_by_scene(
    megadepth_root: Path, tmp_path: Path
) -> None:
    """Each scene is marked as it finishes: SIGKILLed after the first, the rerun keeps that
    scene untouched (its files and marker as they were) and does only the others."""
    import signal
    import subprocess
    import time

    from doppel_data.scene import markers
    from tests.helpers import cli, command

    root = tmp_path / "md" / "MegaDepth_v1_SfM"
    names = ["a_scene", "b_scene", "c_scene"]
    for name in names:
        shutil.copytree(megadepth_root / "MegaDepth_v1_SfM" / "sacre_coeur", root / name)
    out = tmp_path / "out"
    args = ["megadepth", root.parent, "--out", out, "--max-pairs", 2, "--overlap", 0.05, 0.9,
            "--max-image-size", 640]  # fmt: skip
    proc = subprocess.Popen(command(*args), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    first = out / names[0]
    deadline = time.monotonic() + 300
    while markers.read(first, "megadepth") is None and proc.poll() is None:
        assert time.monotonic() < deadline
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert markers.read(first, "megadepth") is not None
    assert markers.read(out, "megadepth") is None  # the run as a whole did not finish
    kept = {p: p.stat().st_mtime_ns for p in [first / "pairs.parquet", *first.glob(".doppel/*")]}
    again = cli(*args)
    assert again.returncode == 0, again.stderr
    assert f"{names[0]}: done before with these settings, kept" in again.stderr
    assert {p: p.stat().st_mtime_ns for p in kept} == kept
    for name in names:
        assert markers.read(out / name, "megadepth") is not None
        assert len(pd.read_parquet(out / name / "pairs.parquet")) == 4  # 2 and their mirrors
    assert markers.read(out, "megadepth")["summary"] == {"scenes": 3, "kept": 1}
