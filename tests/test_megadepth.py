"""megadepth on a real reconstruction made from ../shared/data and on pycolmap's synthetic one."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pycolmap
import pytest

from doppel_data.colmap import options as colmap
from doppel_data.errors import UsageError
from doppel_data.stages.megadepth import runner as megadepth
from tests.helpers import run_stage


def _set_overlap(rec: pycolmap.Reconstruction, a: str, b: str) -> float:
    seen: dict[str, set[int]] = {}
    for pid, point in rec.points3D.items():
        for el in point.track.elements:
            seen.setdefault(rec.images[el.image_id].name, set()).add(pid)
    shared = len(seen[a] & seen[b])
    return min(shared / len(seen[a]), shared / len(seen[b]))


def check_overlaps(rec: pycolmap.Reconstruction) -> pd.DataFrame:
    ov = megadepth.overlaps(rec)
    assert len(ov) > 0 and ov["overlap"].between(0, 1).all()
    rng = np.random.default_rng(0)
    for k in rng.choice(len(ov), min(20, len(ov)), replace=False):
        row = ov.iloc[k]
        assert row["overlap"] == pytest.approx(_set_overlap(rec, row["name_a"], row["name_b"]))
    return ov


def test_overlaps_on_pycolmap_synthetic_dataset() -> None:
    options = pycolmap.SyntheticDatasetOptions()
    options.num_points3D = 300
    check_overlaps(pycolmap.synthesize_dataset(options))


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
    rec = pycolmap.Reconstruction(
        megadepth_root / "MegaDepth_v1_SfM" / "sacre_coeur" / "sparse" / "manhattan" / "0"
    )
    assert rec.num_images() >= 8
    check_overlaps(rec)
    config = megadepth.MegaDepthConfig(root=megadepth_root, overlap=(0.05, 0.9), max_pairs=8)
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
        megadepth.MegaDepthConfig(root=megadepth_root, exclude=["sacre_coeur"]),
        tmp_path / "x",
    )
    assert not (tmp_path / "x" / "sacre_coeur").exists()


def test_no_model_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="no COLMAP model"):
        run_stage("megadepth", megadepth.MegaDepthConfig(root=tmp_path), tmp_path / "out")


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
