"""Large scenes: the sparse KNN filter against dense cosine, the filter on pairs mined
elsewhere, streamed retrieval and resumable matching."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from doppel_data.scene import schemas
from doppel_data.scene.files import write_table
from doppel_data.stages.mine_pairs import knn
from doppel_data.stages.mine_pairs.config import FilterConfig


def dense_votes(labels: np.ndarray, adj: np.ndarray, k: int) -> list[list[int]]:
    """Each image's voting neighbours by dense cosine, most similar first, ties by index."""
    norms = np.linalg.norm(adj, axis=1)
    unit = adj / np.where(norms > 0, norms, 1)[:, None]
    sim = unit @ unit.T
    out = []
    for i in range(len(labels)):
        order = sorted(
            (j for j in range(len(labels)) if j != i and sim[i, j] > 1e-9),
            key=lambda j: (-round(sim[i, j], 9), j),
        )
        out.append(order[:k])
    return out


def graph(seed: int, n: int, m: int, weights: str) -> tuple[list[str], pd.DataFrame, np.ndarray]:
    rng = np.random.default_rng(seed)
    a, b = rng.integers(0, n, m), rng.integers(0, n, m)
    a, b = a[a != b], b[a != b]
    # "ties": few distinct weights, so equal similarities are common
    w = rng.integers(15, 17, a.size) if weights == "ties" else rng.integers(15, 400, a.size)
    ids = [f"i{x:03d}" for x in range(n)]
    pairs = pd.DataFrame(
        {
            "image_a": np.array(ids)[a],
            "image_b": np.array(ids)[b],
            "n_inliers": w,
            "verified": rng.random(a.size) < 0.9,
        }
    )
    adj = np.zeros((n, n))
    v = pairs["verified"].to_numpy()
    np.add.at(adj, (a[v], b[v]), w[v])
    np.add.at(adj, (b[v], a[v]), w[v])
    return ids, pairs, adj


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    n=st.integers(2, 40),
    density=st.floats(0.0, 3.0),
    k=st.integers(1, 6),
    weights=st.sampled_from(["spread", "ties"]),
)
def test_sparse_knn_finds_the_dense_cosine_neighbours(
    seed: int, n: int, density: float, k: int, weights: str
) -> None:
    ids, pairs, adj = graph(seed, n, int(density * n), weights)
    labels = np.array(["north", "south"])[np.random.default_rng(seed).integers(0, 2, n)]
    config = FilterConfig(knn_k=k)
    votes = knn.knn_votes(ids, list(labels), pairs, config)
    want = dense_votes(labels, adj, k)
    got = [[ids.index(x) for x in row] for row in votes["neighbours"]]
    assert got == want
    agree = [np.mean(labels[w] == labels[i]) if w else np.nan for i, w in enumerate(want)]
    np.testing.assert_allclose(votes["agreement"].to_numpy(float), agree)
    flagged = [
        len(w) >= config.min_neighbours and a < config.min_agreement
        for w, a in zip(want, agree, strict=True)
    ]
    assert votes["flagged"].tolist() == flagged


def test_filter_runs_on_a_folder_of_two_parquet_files(tmp_path: Path) -> None:
    """Pairs mined elsewhere: images.parquet with the columns every reader needs, and
    pairs.parquet; no images, no database, no marker."""
    scene = tmp_path / "elsewhere"
    scene.mkdir()
    n = 60
    truth = np.where(np.arange(n) < n // 2, "north", "south")
    labels = truth.copy()
    labels[[3, 40]] = ["south", "north"]  # filed under the wrong side
    ids = [f"x:{i}" for i in range(n)]
    images = pd.DataFrame(
        {
            "image_id": ids,
            "local_path": [f"images/{i}.jpg" for i in range(n)],
            "sha1": None,
            "direction": labels,
            "status": "ok",
        }
    )
    write_table(
        pa.Table.from_pandas(images, schemas.IMAGES_READ, preserve_index=False),
        scene / "images.parquet",
    )
    rng = np.random.default_rng(1)
    rows = []
    for i in range(n):
        for j in range(i + 1, n):
            if rng.random() < 0.4:
                same = truth[i] == truth[j]
                rows.append(
                    {
                        "scene": "elsewhere",
                        "image_a": ids[i],
                        "image_b": ids[j],
                        "n_kp_a": 900,
                        "n_kp_b": 900,
                        "n_raw_matches": 200,
                        "config": "CALIBRATED",
                        "n_inliers": int(rng.integers(80, 200) if same else rng.integers(15, 30)),
                        "verified": True,
                        "direction_a": labels[i],
                        "direction_b": labels[j],
                        "label": int(labels[i] == labels[j]),
                    }
                )
    write_table(pa.Table.from_pylist(rows, schema=schemas.PAIRS), scene / "pairs.parquet")
    cmd = [sys.executable, "-m", "doppel_data.cli", "filter", str(scene)]
    out = subprocess.run(cmd, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    votes = pd.read_parquet(scene / "suspicious.parquet")
    assert set(votes.loc[votes["flagged"], "image_id"]) == {"x:3", "x:40"}
    assert "flagged 2/60 images" in out.stderr


@pytest.mark.parametrize("missing", ["images.parquet", "pairs.parquet"])
def test_filter_names_the_missing_file(tmp_path: Path, missing: str) -> None:
    test_filter_runs_on_a_folder_of_two_parquet_files(tmp_path)
    scene = tmp_path / "elsewhere"
    (scene / missing).unlink()
    cmd = [sys.executable, "-m", "doppel_data.cli", "filter", str(scene)]
    out = subprocess.run(cmd, capture_output=True, text=True)
    assert out.returncode == 2 and missing in out.stderr and "Traceback" not in out.stderr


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
    scene = synth.run(cfg, tmp_path)
    config = mine.MineConfig(max_num_features=1024, exhaustive_max=10, k=5)
    first = pd.read_parquet(mine.run(config, scene))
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
        again = pd.read_parquet(mine.run(config, scene))
    text = caplog.text
    assert "written by an earlier run" in text
    assert f"matching {len(gone):,}/{len(lines):,} candidate pairs" in text
    key = ["image_a", "image_b"]
    both = first.merge(again, on=key, suffixes=("", "_again"))
    assert len(both) == len(first) == len(again)
    assert (both["n_raw_matches"] == both["n_raw_matches_again"]).mean() > 0.9
    # other settings choose other candidates: a new file replaces the old one
    monkeypatch.undo()
    mine.run(mine.MineConfig(max_num_features=1024, exhaustive_max=10, k=3), scene)
    files_now = list((scene / "colmap").glob("candidates-*.txt"))
    assert len(files_now) == 1 and files_now != files


def test_device_cuda_without_a_cuda_build_says_how_to_install_it(tmp_path: Path) -> None:
    import pycolmap

    from doppel_data.stages.sources import synth

    if pycolmap.has_cuda:
        pytest.skip("this pycolmap is a CUDA build")
    scene = synth.run(synth.SynthConfig(scene="s", seed=0, views=1, difficulty=0.0), tmp_path)
    cmd = [sys.executable, "-m", "doppel_data.cli", "mine-pairs", str(scene), "--device", "cuda"]
    out = subprocess.run(cmd, capture_output=True, text=True)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert "pycolmap-cuda12" in out.stderr and "docs/scale.md" in out.stderr
