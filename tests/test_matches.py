"""Per-pair match files: the official frame and format, the content cache, the export."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from PIL import Image

from doppel_data.colmap.database import Database
from doppel_data.images.frame import frame_size, prepare, to_frame
from doppel_data.scene.folder import parse_manifest_path
from tests.helpers import cli


def to_compute(proc: subprocess.CompletedProcess) -> int:
    """The "N to compute" figure the command logs."""
    text = " ".join(proc.stderr.split())
    return int(text.split(" to compute")[0].rsplit(" ", 1)[1].replace(",", ""))


@pytest.mark.parametrize(
    ("size", "frame"),
    [
        ((4000, 3000), (1024, 768)),
        ((1000, 333), (1024, 336)),
        ((333, 1000), (336, 1024)),
        ((640, 480), (1024, 768)),
        ((5000, 20), (1024, 8)),
    ],
)
def test_frame_is_the_official_resize(size: tuple[int, int], frame: tuple[int, int]) -> None:
    assert frame_size(*size) == frame
    pts = np.array([[size[0], size[1]]], np.float32)
    assert np.allclose(to_frame(pts, *size), [frame])


def test_prepared_image_is_padded_square_with_its_mask(tmp_path: Path) -> None:
    Image.new("RGB", (1000, 333), (255, 255, 255)).save(tmp_path / "w.png")
    image, mask = prepare(tmp_path / "w.png")
    assert image.shape == (1, 1024, 1024) and mask.shape == (1024, 1024)
    assert image[0, :336, :1024].min() == pytest.approx(1.0) and image[0, 336:].max() == 0
    assert mask[:336].all() and not mask[336:].any()


def test_colmap_matches_exported_as_the_official_loader_reads_them(
    split_dir: Path, tmp_path: Path
) -> None:
    cache = tmp_path / "cache"
    first = cli("matches", split_dir, "--matcher", "colmap", "--cache", cache)
    assert first.returncode == 0, first.stderr
    out = tmp_path / "export"
    proc = cli("export", split_dir, "--matches", "colmap", "--out", out)
    assert proc.returncode == 0, proc.stderr
    folders = {
        "train_pairs_noflip": ("train_set_noflip", "train_set_noflip"),
        "train_pairs_flip": ("train_set_flip", "train_set_flip"),
        "test_pairs": ("test_set", "test_set"),
    }
    checked = 0
    for name, (images, matches) in folders.items():
        info = np.load(out / "pairs_metadata" / f"{name}.npy", allow_pickle=True)
        for idx in range(len(info)):
            name0, name1, _label, num_matches = info[idx]  # the official loader's lines
            pair = np.load(out / "loftr_matches" / matches / f"{idx}.npy", allow_pickle=True)
            pair = pair.item()
            kpt0, kpt1, conf = np.array(pair["kpt0"]), np.array(pair["kpt1"]), pair["conf"]
            assert kpt0.shape == kpt1.shape == (len(conf), 2)
            assert int((conf > 0.8).sum()) == int(num_matches)  # verified = what COLMAP kept
            for pts, n in ((kpt0, name0), (kpt1, name1)):
                w, h = frame_size(*Image.open(out / "images" / images / n).size)
                assert len(pts) == 0 or (pts.min() >= 0 and (pts.max(0) <= [w, h]).all())
            checked += 1
    assert checked > 10


def test_colmap_matches_are_the_databases_rescaled(split_dir: Path, tmp_path: Path) -> None:
    cli("matches", split_dir, "--matcher", "colmap", "--cache", tmp_path / "c")
    index = pd.read_parquet(split_dir / "matches_colmap.parquet")
    test = pd.read_parquet(split_dir / "test.parquet")
    row = test.iloc[0]
    _, scene, name_a = parse_manifest_path(row["path_a"])
    name_b = parse_manifest_path(row["path_b"])[2]
    scene_dir = (split_dir / "data" / "scenes" / scene).resolve()
    pa, pb, verified = Database(scene_dir / "colmap" / "database.db").match_points(name_a, name_b)
    file = index.loc[(index["set"] == "test") & (index["row"] == 0), "file"].iloc[0]
    got = np.load(file, allow_pickle=True).item()
    assert np.allclose(got["kpt0"], to_frame(pa, *Image.open(scene_dir / name_a).size))
    assert np.allclose(got["kpt1"], to_frame(pb, *Image.open(scene_dir / name_b).size))
    assert np.array_equal(got["conf"] > 0.8, verified) and verified.sum() == row["n_inliers"]


def test_cache_is_keyed_by_content_and_resumes(split_dir: Path, tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    first = cli("matches", split_dir, "--matcher", "colmap", "--cache", cache)
    n = to_compute(first)
    files = sorted(cache.rglob("*.npy"))
    assert n == len(files) > 0
    again = cli("matches", split_dir, "--matcher", "colmap", "--cache", cache)
    assert to_compute(again) == 0
    for f in files[:3]:  # as if killed before these were written
        f.unlink()
    assert to_compute(cli("matches", split_dir, "--matcher", "colmap", "--cache", cache)) == 3
    other = tmp_path / "m2"  # another seed: other rows, the same image pairs where they overlap
    proc = cli(
        "split",
        "--scenes",
        split_dir / "data" / "scenes",
        "--landmarks",
        split_dir / "landmarks.csv",
        "--seed",
        1,
        "--out",
        other,
    )
    assert proc.returncode == 0, proc.stderr
    proc = cli("matches", other, "--matcher", "colmap", "--cache", cache)
    index = pd.read_parquet(other / "matches_colmap.parquet")
    assert to_compute(proc) == len(set(index["file"]) - {str(f) for f in files})
    assert not list(cache.rglob(".tmp-*"))


@pytest.mark.slow
def test_ray_tasks_write_the_same_files(split_dir: Path, tmp_path: Path) -> None:
    pytest.importorskip("ray")
    local, spread = tmp_path / "local", tmp_path / "ray"
    assert cli("matches", split_dir, "--matcher", "colmap", "--cache", local).returncode == 0
    proc = cli(
        "matches",
        split_dir,
        "--matcher",
        "colmap",
        "--executor",
        "ray",
        "--chunk",
        7,
        "--cache",
        spread,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    a = {f.relative_to(local): f.read_bytes() for f in local.rglob("*.npy")}
    b = {f.relative_to(spread): f.read_bytes() for f in spread.rglob("*.npy")}
    assert a == b and len(a) > 10


@pytest.mark.torch
@pytest.mark.slow
def test_loftr_needs_weights_and_reads_both_checkpoint_layouts(
    synth_dataset: Path, tmp_path: Path
) -> None:
    torch = pytest.importorskip("torch")
    kornia_feature = pytest.importorskip("kornia.feature")
    manifest = tmp_path / "m"  # one test pair of each label, nothing else: LoFTR is slow on CPU
    proc = cli(
        "split",
        "--scenes",
        synth_dataset / "scenes",
        "--landmarks",
        synth_dataset / "landmarks.csv",
        "--max-pairs",
        0,
        "--test-pairs",
        2,
        "--out",
        manifest,
    )
    assert proc.returncode == 0, proc.stderr
    proc = cli("matches", manifest, "--matcher", "loftr")
    assert proc.returncode == 2 and "--weights" in proc.stderr and "Traceback" not in proc.stderr
    model = kornia_feature.LoFTR(pretrained=None)  # random weights: the format, not the quality
    official = tmp_path / "outdoor_ds.ckpt"
    torch.save({"state_dict": {f"matcher.{k}": v for k, v in model.state_dict().items()}}, official)
    plain = tmp_path / "kornia.pt"
    torch.save(model.state_dict(), plain)
    from doppel_data.stages.matches.torch_common import weights_digest

    other = kornia_feature.LoFTR(pretrained=None)  # other random weights: another key
    assert weights_digest(other.state_dict()) != weights_digest(model.state_dict())
    # both layouts load the same tensors: the second run finds every file in the cache (the
    # fingerprint is the loaded weights', not the checkpoint file's)
    cache = tmp_path / "c1"
    for weights, computed in ((official, 2), (plain, 0)):
        proc = cli(
            "matches",
            manifest,
            "--matcher",
            "loftr",
            "--weights",
            weights,
            "--device",
            "cpu",
            "--cache",
            cache,
        )
        assert proc.returncode == 0, proc.stderr[-2000:]
        assert to_compute(proc) == computed
        files = sorted(cache.rglob("*.npy"))
        assert len(files) == 2
        for f in files:
            d = np.load(f, allow_pickle=True).item()
            assert set(d) == {"kpt0", "kpt1", "conf"}
            assert d["kpt0"].shape == d["kpt1"].shape == (len(d["conf"]), 2)
            assert d["kpt0"].dtype == np.float32
    (tmp_path / "bad.ckpt").write_bytes(b"not a checkpoint")
    proc = cli(
        "matches",
        manifest,
        "--matcher",
        "loftr",
        "--weights",
        tmp_path / "bad.ckpt",
        "--cache",
        tmp_path / "c3",
    )
    assert proc.returncode == 2 and "not a torch checkpoint" in proc.stderr
