"""hloc both ways: ``export --format hloc`` read back with h5py in hloc's layout, and
``adopt --from-hloc`` on files written here from a mined scene's database."""

from __future__ import annotations

import shutil
import sqlite3
from pathlib import Path

import h5py
import numpy as np
import pandas as pd
import pytest
from PIL import Image

from doppel_data.images.frame import frame_size
from doppel_data.publish.manifest import SETS
from doppel_data.scene import markers
from tests.helpers import cli, refused

pytestmark = pytest.mark.slow


def _pair(h5: h5py.File, a: str, b: str) -> tuple[np.ndarray, np.ndarray]:
    """(index pairs in (a, b) order, scores), looked up as hloc's readers look a pair up."""
    for sep in ("/", "_"):
        for x, y, flip in ((a, b, False), (b, a, True)):
            key = sep.join((x.replace("/", "-"), y.replace("/", "-")))
            if key in h5:
                m0 = h5[key]["matches0"][()]
                idx = np.where(m0 != -1)[0]
                m = np.stack([idx, m0[idx]], -1)
                return (np.flip(m, -1) if flip else m), h5[key]["matching_scores0"][()][idx]
    raise AssertionError(f"no pair {a} {b}")


def check_hloc_export(manifest: Path, out: Path, matcher: str) -> int:
    """Every pair of every set read back: keypoints within 1e-4 px of the match file's (in
    the original image, minus 0.5), matches and scores equal; returns the pairs checked."""
    index = pd.read_parquet(manifest / f"matches_{matcher}.parquet")
    checked = 0
    with h5py.File(out / "features.h5", "r") as feats, h5py.File(out / "matches.h5", "r") as mh:
        for s in SETS:
            lines = (out / f"pairs-{s}.txt").read_text().splitlines()
            labels = pd.read_csv(out / f"labels-{s}.csv")
            rows = pd.read_parquet(manifest / f"{s}.parquet")
            assert len(lines) == len(labels) == len(rows)
            assert (labels["label"].to_numpy() == rows["label"].to_numpy()).all()
            for k, line in enumerate(lines):  # every pair
                a, b = line.split()
                m, scores = _pair(mh, a, b)
                file = index.loc[(index["set"] == s) & (index["row"] == k), "file"].iloc[0]
                want = np.load(file, allow_pickle=True).item()
                got, expected = [], []
                for name, side, col in ((a, 0, "kpt0"), (b, 1, "kpt1")):
                    size = Image.open(out / "images" / name).size
                    assert tuple(feats[name]["image_size"][()]) == size
                    w, h = frame_size(*size)
                    expected.append(want[col] / np.array([w / size[0], h / size[1]]) - 0.5)
                    kp = feats[name]["keypoints"][()]
                    assert kp.dtype == np.float32 and kp.shape[1] == 2
                    got.append(kp[m[:, side]])
                # the same matches, in any order: sorted by where they are in both images
                order_got = np.lexsort((*got[1].T, *got[0].T))
                order_want = np.lexsort((*expected[1].T, *expected[0].T))
                for g, e in zip(got, expected, strict=True):
                    assert len(g) == len(e)
                    assert np.abs(g[order_got] - e[order_want]).max(initial=0) < 1e-4
                assert np.array_equal(scores[order_got], want["conf"][order_want])
                checked += 1
    return checked


def test_export_hloc_with_colmap_matches(split_dir: Path, tmp_path: Path) -> None:
    assert (
        cli("matches", split_dir, "--matcher", "colmap", "--cache", tmp_path / "c").returncode == 0
    )
    out = tmp_path / "hloc"
    proc = cli("export", split_dir, "--format", "hloc", "--matches", "colmap", "--out", out)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert check_hloc_export(split_dir, out, "colmap") == sum(
        len(pd.read_parquet(split_dir / f"{s}.parquet")) for s in SETS
    )
    with h5py.File(out / "features.h5", "r") as feats:
        name = (out / "pairs-test.txt").read_text().split()[0]
        group = feats[name]
        assert group["descriptors"].shape == (128, len(group["keypoints"]))  # SIFT: D x N
    assert cli("validate", "--export", out).returncode == 0
    refused(cli("export", split_dir, "--format", "hloc", "--out", tmp_path / "x"), 2, "--matches")


def _hloc_dir(scene: Path, folder: Path, strip: bool) -> list[tuple[str, str]]:
    """hloc's files for a mined scene, from its database: keypoints (minus 0.5) and raw
    matches; names as hloc writes them given the scene folder, or ``images/`` (``strip``)."""
    folder.mkdir()
    con = sqlite3.connect(scene / "colmap" / "database.db")
    names = dict(con.execute("SELECT image_id, name FROM images"))
    hname = {i: n.removeprefix("images/") if strip else n for i, n in names.items()}
    pairs = []
    with h5py.File(folder / "features.h5", "w") as feats:
        for iid, rows, cols, data in con.execute(
            "SELECT image_id, rows, cols, data FROM keypoints"
        ):
            kp = np.frombuffer(data, np.float32).reshape(rows, cols)[:, :2] - 0.5
            group = feats.create_group(hname[iid])
            group.create_dataset("keypoints", data=kp)
    with h5py.File(folder / "matches.h5", "w") as mh:
        for pid, rows, data in con.execute(
            "SELECT pair_id, rows, data FROM matches WHERE rows > 0"
        ):
            a, b = pid // 2147483647, pid % 2147483647
            m = np.frombuffer(data, np.uint32).reshape(rows, 2)
            n0 = con.execute("SELECT rows FROM keypoints WHERE image_id = ?", (a,)).fetchone()[0]
            m0 = np.full(n0, -1, np.int32)
            m0[m[:, 0]] = m[:, 1]
            key = f"{hname[a].replace('/', '-')}/{hname[b].replace('/', '-')}"
            group = mh.create_group(key)
            group.create_dataset("matches0", data=m0)
            group.create_dataset("matching_scores0", data=np.ones(n0, np.float32))
            pairs.append((hname[a], hname[b]))
    con.close()
    (folder / "pairs-exhaustive.txt").write_text("".join(f"{a} {b}\n" for a, b in pairs))
    return pairs


@pytest.mark.parametrize("strip", [False, True], ids=["scene-folder", "images-folder"])
def test_adopt_from_hloc_verifies_as_mine_pairs(
    mined_scene: Path, tmp_path: Path, strip: bool
) -> None:
    scene = tmp_path / "arch"
    shutil.copytree(mined_scene, scene)
    mined = pd.read_parquet(scene / "pairs.parquet").set_index(["image_a", "image_b"])
    _hloc_dir(scene, tmp_path / "hloc", strip)
    (scene / "pairs.parquet").unlink()
    proc = cli("adopt", scene, "--from-hloc", tmp_path / "hloc", "--source", "hloc sift")
    assert proc.returncode == 0, proc.stderr[-2000:]
    adopted = pd.read_parquet(scene / "pairs.parquet").set_index(["image_a", "image_b"])
    assert set(adopted.index) == set(mined.index)
    both = mined.join(adopted, rsuffix="_hloc")
    assert (both["n_raw_matches"] == both["n_raw_matches_hloc"]).all()
    assert (both["n_inliers"] - both["n_inliers_hloc"]).abs().max() <= 2
    clear = (both["n_inliers"] - 15).abs() > 2
    assert (both.loc[clear, "verified"] == both.loc[clear, "verified_hloc"]).all()
    assert (both["label"].fillna(-1) == both["label_hloc"].fillna(-1)).all()
    assert markers.read(scene, "adopt")["summary"]["source"] == "hloc sift"
    assert cli("filter", scene).returncode == 0  # the filter takes it as any adopted scene


def test_adopt_from_hloc_refuses_bad_input(mined_scene: Path, tmp_path: Path) -> None:
    scene = tmp_path / "arch"
    shutil.copytree(mined_scene, scene)
    pairs = _hloc_dir(scene, tmp_path / "h", strip=False)
    folder = tmp_path / "h"

    def adopt() -> object:
        return cli("adopt", scene, "--from-hloc", folder)

    (folder / "pairs-exhaustive.txt").write_text("images/nowhere.jpg images/else.jpg\n")
    refused(adopt(), 2, "match no image")
    a, b = pairs[0]
    (folder / "pairs-exhaustive.txt").write_text(f"{a} {b}\n{b} {b}\n")
    refused(adopt(), 2, "no matches group")
    (folder / "pairs-exhaustive.txt").write_text(f"{a} {b}\n")
    (folder / "matches.h5").write_bytes(b"not hdf5 at all")
    refused(adopt(), 2, "not an HDF5 file")
