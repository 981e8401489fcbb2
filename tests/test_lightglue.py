"""LightGlue through the matcher interface: SIFT from the scene database, DISK, weights in
both layouts, mixed precision, the cache's keys, and the official loader reading an export.

Real weights are not on this machine. A LightGlue whose layers pass descriptors through
unchanged and whose assignment is a sharp descriptor similarity (weights made here) matches
like a mutual nearest neighbour, which makes its output checkable against COLMAP's own."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from PIL import Image

from doppel_data.colmap.database import Database
from doppel_data.images.frame import frame_size, to_frame
from doppel_data.scene.folder import parse_manifest_path
from tests.test_matches import cli, to_compute

pytestmark = [pytest.mark.torch, pytest.mark.xdist_group("lightglue")]
torch = pytest.importorskip("torch")
kornia_feature = pytest.importorskip("kornia.feature")

SIFT = {"input_dim": 128, "add_scale_ori": True}


def nearest_neighbour_weights(**preset: object) -> dict[str, object]:
    """kornia-layout LightGlue weights: identity input, zero messages, a sharp similarity."""
    model = kornia_feature.LightGlue(features=None, **preset)
    out = {}
    for k, v in model.state_dict().items():
        w = torch.zeros_like(v)
        if k == "input_proj.weight":
            w[: v.shape[1]] = torch.eye(v.shape[1])
        elif k.endswith("final_proj.weight"):
            w = torch.eye(v.shape[0]) * 30
        elif k.endswith("matchability.bias"):
            w = torch.full_like(v, 10.0)
        elif k == "confidence_thresholds":
            w = v
        out[k] = w
    return out


def official_layout(state: dict[str, object]) -> dict[str, object]:
    """The LightGlue release's names (self_attn.<i>, cross_attn.<i>), derived buffers left out."""
    out = {}
    for k, v in state.items():
        if k == "confidence_thresholds":
            continue
        for part in ("self_attn", "cross_attn"):
            if k.startswith("transformers.") and f".{part}." in k:
                i = k.split(".")[1]
                k = f"{part}.{i}." + k.split(f".{part}.", 1)[1]
        out[k] = v
    return out


@pytest.fixture(scope="module")
def small(synth_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A manifest of four test pairs (two of each label) over the synth scenes, no other."""
    root = tmp_path_factory.mktemp("lg")
    shutil.copytree(synth_dataset, root / "ds", symlinks=True)
    proc = cli(
        "split",
        "--scenes",
        root / "ds" / "scenes",
        "--landmarks",
        root / "ds" / "landmarks.csv",
        "--max-pairs",
        0,
        "--test-pairs",
        4,
        "--out",
        root / "m",
    )
    assert proc.returncode == 0, proc.stderr
    return root / "m"


@pytest.fixture(scope="module")
def weights(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("weights")
    state = nearest_neighbour_weights(**SIFT)
    files = {
        "kornia": root / "sift_kornia.pt",
        "official": root / "sift_lightglue.pth",
        "disk": root / "disk_lightglue.pth",
        "disk_net": root / "depth-save.pth",
        "loftr": root / "outdoor_ds.ckpt",
    }
    torch.save(state, files["kornia"])
    torch.save(official_layout(state), files["official"])
    torch.save(nearest_neighbour_weights(input_dim=128), files["disk"])
    torch.manual_seed(0)
    torch.save({"extractor": kornia_feature.DISK().state_dict()}, files["disk_net"])
    torch.save({"state_dict": kornia_feature.LoFTR(pretrained=None).state_dict()}, files["loftr"])
    return files


def _close_to_any(points: np.ndarray, candidates: np.ndarray) -> np.ndarray:
    d = np.linalg.norm(points[:, None, :] - candidates[None, :, :], axis=2)
    return d.min(axis=1) < 1e-3


def test_sift_from_the_database_matches_like_colmap(
    small: Path, weights: dict[str, Path], tmp_path: Path
) -> None:
    cache = tmp_path / "cache"
    proc = cli(
        "matches",
        small,
        "--matcher",
        "lightglue",
        "--weights",
        weights["official"],
        "--cache",
        cache,
        "--device",
        "cpu",
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    n = to_compute(proc)
    assert n == len(set(pd.read_parquet(small / "matches_lightglue.parquet")["key"])) > 0
    index = pd.read_parquet(small / "matches_lightglue.parquet")
    rows = pd.read_parquet(small / "test.parquet")
    checked = 0
    for r in rows.itertuples(index=False):
        file = index.loc[index["pair_id"] == r.pair_id, "file"].iloc[0]
        got = np.load(file, allow_pickle=True).item()
        _, scene, name_a = parse_manifest_path(r.path_a)
        name_b = parse_manifest_path(r.path_b)[2]
        scene_dir = (small / "data" / "scenes" / scene).resolve()
        db = Database(scene_dir / "colmap" / "database.db")
        size_a = Image.open(scene_dir / name_a).size
        kp_a = to_frame(db.features(name_a)[0][:, :2], *size_a)
        assert got["kpt0"].dtype == np.float32 and got["kpt0"].shape == got["kpt1"].shape
        assert _close_to_any(got["kpt0"], kp_a).all()  # the database's own keypoints
        w, h = frame_size(*size_a)
        assert (got["kpt0"].max(0) <= [w, h]).all()
        assert ((got["conf"] >= 0) & (got["conf"] <= 1)).all()
        # a mutual nearest neighbour on the same descriptors finds COLMAP's verified matches
        found = db.match_points(name_a, name_b)
        if found is not None and r.n_inliers >= 30:
            size_b = Image.open(scene_dir / name_b).size
            colmap = np.hstack(
                [to_frame(found[0][found[2]], *size_a), to_frame(found[1][found[2]], *size_b)]
            )
            keep = got["conf"] > 0.8
            confident = np.hstack([got["kpt0"][keep], got["kpt1"][keep]])
            assert _close_to_any(colmap, confident).mean() > 0.3, r.pair_id
            checked += 1
    assert checked >= 2
    # kornia's layout holds the same tensors: nothing to compute again
    again = cli(
        "matches",
        small,
        "--matcher",
        "lightglue",
        "--weights",
        weights["kornia"],
        "--cache",
        cache,
        "--device",
        "cpu",
    )
    assert again.returncode == 0 and to_compute(again) == 0
    other = cli(
        "matches",
        small,
        "--matcher",
        "lightglue",
        "--weights",
        weights["kornia"],
        "--cache",
        cache,
        "--max-keypoints",
        256,
        "--device",
        "cpu",
    )
    assert to_compute(other) == n  # other settings: other keys


def test_bad_weights_are_one_line(small: Path, weights: dict[str, Path], tmp_path: Path) -> None:
    (tmp_path / "junk.pth").write_bytes(b"junk")
    cases = [
        (("--weights", tmp_path / "junk.pth"), "not a torch checkpoint"),
        (("--weights", weights["loftr"]), "not LightGlue weights for --features sift"),
        (
            (
                "--weights",
                weights["official"],
                "--features",
                "disk",
                "--feature-weights",
                weights["disk_net"],
            ),
            "not LightGlue weights for --features disk",
        ),
        (
            (
                "--weights",
                weights["disk"],
                "--features",
                "disk",
                "--feature-weights",
                weights["official"],
            ),
            "--feature-weights",
        ),
        ((), "--weights PATH is needed"),
    ]
    for args, message in cases:
        proc = cli("matches", small, "--matcher", "lightglue", *args, "--cache", tmp_path / "c")
        assert proc.returncode == 2, (args, proc.stderr[-1000:])
        assert message in proc.stderr and "Traceback" not in proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr


def test_mixed_precision_stays_within_tolerance(small: Path, weights: dict[str, Path]) -> None:
    """bf16 (CPU autocast): at least 90% of fp32's confident matches, at the same points."""
    from doppel_data.publish import matcher_names
    from doppel_data.stages.matches.config import MatchesConfig

    rows = pd.read_parquet(small / "test.parquet")
    out = {}
    for precision in ("fp32", "bf16"):
        config = MatchesConfig(
            manifest_dir=small,
            matcher="lightglue",
            device="cpu",
            weights=weights["kornia"],
            precision=precision,
        )
        matcher = matcher_names.build(config)
        out[precision] = matcher.match(rows)
        assert matcher.fingerprint(rows["path_a"].iloc[0]) not in {"", None}
    for full, half in zip(out["fp32"], out["bf16"], strict=True):
        keep = full["conf"] > 0.8
        pairs_full = np.hstack([full["kpt0"][keep], full["kpt1"][keep]])
        pairs_half = np.hstack([half["kpt0"], half["kpt1"]])
        assert len(pairs_full) > 10
        assert _close_to_any(pairs_full, pairs_half).mean() >= 0.9


@pytest.mark.slow
def test_disk_features_and_the_official_loader_reads_the_export(
    small: Path, weights: dict[str, Path], tmp_path: Path
) -> None:
    """DISK (random weights) is another fingerprint; the export's files read as the official
    dataset class reads them."""
    proc = cli(
        "matches",
        small,
        "--matcher",
        "lightglue",
        "--features",
        "disk",
        "--weights",
        weights["disk"],
        "--feature-weights",
        weights["disk_net"],
        "--max-keypoints",
        512,
        "--cache",
        tmp_path / "c",
        "--device",
        "cpu",
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert to_compute(proc) > 0
    out = tmp_path / "export"
    proc = cli("export", small, "--matches", "lightglue", "--out", out)
    assert proc.returncode == 0, proc.stderr[-2000:]
    for name, images in (("test_pairs", "test_set"),):
        info = np.load(out / "pairs_metadata" / f"{name}.npy", allow_pickle=True)
        for idx in range(len(info)):
            name0, name1, _label, _n = info[idx]  # the official loader's lines
            pair = np.load(out / "loftr_matches" / images / f"{idx}.npy", allow_pickle=True).item()
            kpt0, kpt1, conf = np.array(pair["kpt0"]), np.array(pair["kpt1"]), pair["conf"]
            assert kpt0.shape == kpt1.shape == (len(conf), 2) and len(conf) > 0
            for pts, n in ((kpt0, name0), (kpt1, name1)):
                w, h = frame_size(*Image.open(out / "images" / images / n).size)
                assert pts.min() >= 0 and (pts.max(0) <= [w, h]).all()


def test_lightglue_matches_exported_as_hloc_files(
    small: Path, weights: dict[str, Path], tmp_path: Path
) -> None:
    from tests.test_hloc import check_hloc_export

    args = ("--weights", weights["official"], "--cache", tmp_path / "c", "--device", "cpu")
    assert cli("matches", small, "--matcher", "lightglue", *args).returncode == 0
    out = tmp_path / "hloc"
    proc = cli("export", small, "--format", "hloc", "--matches", "lightglue", "--out", out)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert check_hloc_export(small, out, "lightglue") == 4
