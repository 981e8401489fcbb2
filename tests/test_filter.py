"""filter: the KNN mislabel filter, from the dense rule to a 100k-image scene."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from doppel_data.scene import schemas
from doppel_data.scene.files import write_table
from doppel_data.scene.folder import Scene, Verdicts
from doppel_data.stages.mine_pairs import knn
from doppel_data.stages.mine_pairs import runner as mine
from doppel_data.stages.mine_pairs.config import FilterConfig
from doppel_data.stages.sources import import_folder, synth
from tests.helpers import command, run_stage


def test_filter_writes_only_its_own_file_and_readers_see_its_votes(
    mined_scene: Path, tmp_path: Path
) -> None:
    scene = Scene(tmp_path / "c")
    shutil.copytree(mined_scene, scene.root)
    pairs_bytes = scene.pairs.read_bytes()
    flagged = scene.flagged()
    assert flagged and scene.read_pairs()["suspicious"].any()
    run_stage("filter", mine.MineConfig(min_neighbours=10_000), scene)  # nobody is judged
    assert scene.pairs.read_bytes() == pairs_bytes
    assert scene.flagged() == set() and not scene.read_pairs()["suspicious"].any()
    assert "suspicious" not in pd.read_parquet(scene.pairs).columns


def test_planted_mislabels_are_flagged_and_no_others(mined_scene: Path) -> None:
    suspicious = pd.read_parquet(mined_scene / "suspicious.parquet").set_index("image_id")
    images = pd.read_parquet(mined_scene / "images.parquet").set_index("image_id")
    wrong = set(images.index[images["direction"] != images["true_direction"]])
    assert len(wrong) == 2
    assert set(suspicious.index[suspicious["flagged"]]) == wrong
    pairs = Scene(mined_scene).read_pairs()
    touches = pairs["image_a"].isin(wrong) | pairs["image_b"].isin(wrong)
    assert (pairs["suspicious"] == touches).all()


def test_knn_filter_scales_and_finds_planted_mislabels() -> None:
    rng = np.random.default_rng(0)
    n, per = 2000, 40
    truth = np.array(["north", "south"])[rng.integers(0, 2, n)]
    a = rng.integers(0, n, n * per)
    b = rng.integers(0, n, n * per)
    same = truth[a] == truth[b]
    inliers = np.where(same, rng.integers(50, 300, a.size), rng.integers(15, 40, a.size))
    keep = a != b
    ids = np.array([f"i{x}" for x in range(n)])
    pairs = pd.DataFrame(
        {
            "image_a": ids[a[keep]],
            "image_b": ids[b[keep]],
            "n_inliers": inliers[keep],
            "verified": True,
        }
    )
    labels = truth.copy()
    planted = rng.choice(n, 20, replace=False)
    labels[planted] = np.where(labels[planted] == "north", "south", "north")
    suspicious = knn.judge(list(ids), list(labels), pairs, FilterConfig())
    flagged = set(np.flatnonzero(suspicious["flagged"]))
    assert flagged == set(planted)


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
    config = FilterConfig(knn_k=k, rule="paper")
    suspicious = knn.judge(ids, list(labels), pairs, config)
    want = dense_votes(labels, adj, k)
    got = [[ids.index(x) for x in row] for row in suspicious["neighbours"]]
    assert got == want
    agree = [np.mean(labels[w] == labels[i]) if w else np.nan for i, w in enumerate(want)]
    np.testing.assert_allclose(suspicious["agreement"].to_numpy(float), agree)
    flagged = [
        len(w) >= config.min_neighbours and a < config.min_agreement
        for w, a in zip(want, agree, strict=True)
    ]
    assert suspicious["flagged"].tolist() == flagged


def dense_margins(labels: np.ndarray, pairs: pd.DataFrame, ids: list[str]) -> pd.DataFrame:
    """The margin rule's evidence, pair by pair: mean verified matches over the pairs an
    image has with each side (unverified pairs count 0), own side against the best other."""
    rows = []
    for i, me in enumerate(ids):
        mine = pairs[(pairs["image_a"] == me) | (pairs["image_b"] == me)]
        partner = np.where(mine["image_a"] == me, mine["image_b"], mine["image_a"])
        side = labels[[ids.index(p) for p in partner]] if len(partner) else np.array([])
        w = np.where(mine["verified"], mine["n_inliers"], 0).astype(float)
        means = {s: w[side == s].mean() for s in set(side)}
        own = means.get(labels[i], 0.0)
        others = {s: m for s, m in means.items() if s != labels[i]}
        other = max(others.values()) if others else 0.0
        rows.append(
            {
                "own": own,
                "other": other,
                "margin": np.log((other + 1) / (own + 1)),
                "partners": int((w > 0).sum()),
            }
        )
    return pd.DataFrame(rows)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(2, 40), density=st.floats(0.0, 3.0))
def test_margin_rule_matches_a_dense_recomputation(seed: int, n: int, density: float) -> None:
    ids, pairs, _ = graph(seed, n, int(density * n), "spread")
    pairs = pairs.drop_duplicates(["image_a", "image_b"])
    labels = np.array(["north", "south", "east"])[np.random.default_rng(seed).integers(0, 3, n)]
    config = FilterConfig()
    got = knn.judge(ids, list(labels), pairs, config)
    want = dense_margins(labels, pairs, ids)
    np.testing.assert_allclose(got["own_matches"], want["own"])
    np.testing.assert_allclose(got["other_matches"], want["other"])
    np.testing.assert_allclose(got["margin"], want["margin"])
    judged = (want["partners"] >= config.min_neighbours).to_numpy()
    assert np.isnan(got["score"][~judged]).all()
    for side in set(labels[judged]):
        members = judged & (labels == side)
        base = want["margin"][members if members.sum() >= knn.MIN_SIDE else judged]
        spread = max(1.4826 * np.median(np.abs(base - np.median(base))), knn.SPREAD_FLOOR)
        np.testing.assert_allclose(
            got["score"][members], (want["margin"][members] - np.median(base)) / spread
        )
    flags = judged & (want["margin"] > 0).to_numpy() & (got["score"] > config.margin_z).to_numpy()
    assert got["flagged"].tolist() == flags.tolist()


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
    cmd = command("filter", str(scene))
    out = subprocess.run(cmd, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    suspicious = pd.read_parquet(scene / "suspicious.parquet")
    assert set(suspicious.loc[suspicious["flagged"], "image_id"]) == {"x:3", "x:40"}
    assert "flagged 2/60 images" in out.stderr


@pytest.mark.parametrize("missing", ["images.parquet", "pairs.parquet"])
def test_filter_names_the_missing_file(tmp_path: Path, missing: str) -> None:
    test_filter_runs_on_a_folder_of_two_parquet_files(tmp_path)
    scene = tmp_path / "elsewhere"
    (scene / missing).unlink()
    cmd = command("filter", str(scene))
    out = subprocess.run(cmd, capture_output=True, text=True)
    assert out.returncode == 2 and missing in out.stderr and "Traceback" not in out.stderr


@pytest.fixture(scope="module")
def look_alike(tmp_path_factory: pytest.TempPathFactory) -> Scene:
    """Two facades at the default difficulty (as alike as the paper's test scenes), 12 photos
    each, two filed under the wrong side, mined at 640 px: the case the paper's rule fails."""
    config = synth.SynthConfig(scene="alike", seed=29, views=12, mislabel=2, difficulty=0.87)
    scene = Scene(run_stage("synth", config, tmp_path_factory.mktemp("alike")))
    run_stage("mine-pairs", mine.MineConfig(max_image_size=640), scene)
    return scene


def _judged(scene: Scene, rule: str, truth: bool = False) -> tuple[set[str], set[str]]:
    """A rule's flagged images, and the planted ones (synth); with ``truth``, judged on the
    true sides, as a scene with nothing misfiled."""
    images = scene.read_images()
    directions = images["true_direction" if truth else "direction"].tolist()
    pairs = pd.read_parquet(scene.pairs)
    out = knn.judge(images["image_id"].tolist(), directions, pairs, FilterConfig(rule=rule))
    planted = set()
    if "true_direction" in images and not truth:
        planted = set(images.loc[images["direction"] != images["true_direction"], "image_id"])
    return set(out.loc[out["flagged"], "image_id"]), planted


def test_margin_rule_keeps_the_look_alike_sides_and_finds_the_misfiles(look_alike: Scene) -> None:
    margin, planted = _judged(look_alike, "margin")
    paper, _ = _judged(look_alike, "paper")
    assert len(planted) == 2 and planted <= margin and len(margin - planted) <= 1
    assert len(paper - planted) >= 8  # the paper's vote: correct photos out-voted by look-alikes
    unplanted, _ = _judged(look_alike, "margin", truth=True)
    assert len(unplanted) <= 2  # at most a tenth of the scene's 24 photos, with none misfiled


def _real_scene(tmp_path: Path, files: dict[str, list[Path]]) -> Scene:
    root = tmp_path / "tree"
    for side, photos in files.items():
        (root / side).mkdir(parents=True)
        for photo in photos:
            shutil.copy(photo, root / side / photo.name)
    scene = run_stage(
        "import-folder", import_folder.ImportConfig(root=root, scene="real"), tmp_path
    )
    run_stage("mine-pairs", mine.MineConfig(), scene)
    return Scene(scene)


@pytest.mark.slow
def test_the_real_cup_keeps_its_two_look_alike_sides(shared_data: Path, tmp_path: Path) -> None:
    """A mug printed alike on both sides: photos 0-10 (handle left) filed north, 32-44 (handle
    right) south; across the sides they match more than within one."""
    cup = shared_data / "doppelgangers_cup"
    scene = _real_scene(
        tmp_path,
        {
            "north": [cup / f"{i:04d}.jpg" for i in range(0, 12, 2)],
            "south": [cup / f"{i:04d}.jpg" for i in range(32, 46, 2)],
        },
    )
    suspicious = pd.read_parquet(scene.suspicious)
    assert len(suspicious) == 13 and suspicious["flagged"].sum() <= 2
    assert (suspicious["rule"] == "evidence").all()
    paper, _ = _judged(scene, "paper")
    assert len(paper) >= 8  # the paper's rule loses most of the scene


@pytest.mark.slow
def test_a_real_misfile_among_one_facade_is_caught_alone(shared_data: Path, tmp_path: Path) -> None:
    photos = sorted((shared_data / "sacre_coeur").glob("*.jpg"))
    scene = _real_scene(tmp_path, {"north": photos[:-1], "south": photos[-1:]})
    suspicious = pd.read_parquet(scene.suspicious)
    misfile = "folder:south/" + photos[-1].name
    assert set(suspicious.loc[suspicious["flagged"], "image_id"]) == {misfile}


def test_a_scene_the_filter_judged_no_image_of_reads_as_nothing_flagged(tmp_path: Path) -> None:
    """Too few matched photos to judge any: an empty suspicious.parquet, read by every stage."""
    scene = Scene(tmp_path / "few")
    scene.root.mkdir()
    write_table(schemas.SUSPICIOUS_WRITTEN.empty_table(), scene.suspicious)
    assert scene.verdicts() == Verdicts(frozenset(), 0, "") and scene.flagged() == set()


@pytest.fixture(scope="module")
def hard_scene(tmp_path_factory: pytest.TempPathFactory) -> Scene:
    """A synth scene whose sides look much alike (difficulty 0.75), three photos misfiled,
    mined at 640 px as the label-noise benchmark mines: the margin rule finds none of them."""
    root = tmp_path_factory.mktemp("hard")
    config = synth.SynthConfig(scene="h", seed=1505, views=12, mislabel=3, difficulty=0.75)
    scene = Scene(run_stage("synth", config, root))
    run_stage("mine-pairs", mine.MineConfig(max_image_size=640), scene)
    return scene


def _truth(scene: Scene) -> tuple[pd.DataFrame, set[str]]:
    images = scene.read_images()
    return images, set(images["image_id"][images["direction"] != images["true_direction"]])


def test_where_the_inliers_fall_finds_the_misfiles_that_counts_miss(hard_scene: Scene) -> None:
    images, wrong = _truth(hard_scene)
    suspicious = pd.read_parquet(hard_scene.suspicious)
    flagged = set(suspicious.loc[suspicious["flagged"], "image_id"])
    assert (suspicious["rule"] == "evidence").all()
    assert wrong <= flagged and len(flagged - wrong) <= 1
    pairs = pd.read_parquet(hard_scene.pairs)
    margin = knn.judge(
        images["image_id"].tolist(),
        images["direction"].tolist(),
        pairs,
        FilterConfig(rule="margin"),
    )
    assert len(set(margin.loc[margin["flagged"], "image_id"]) & wrong) <= 1
    # the doubt says how sure: every misfile above the cut, the photos filed right far below
    doubt = suspicious.set_index("image_id")["doubt"]
    assert (doubt[list(wrong)] > 0.5).all()
    assert doubt.drop(list(flagged)).median() < 0.05


def test_pair_evidence_is_written_and_tells_a_surface_from_its_look_alike(
    hard_scene: Scene,
) -> None:
    """Same-surface pairs match over more of what both photos see, and leave less of it
    unmatched, than look-alike pairs: the last columns of pairs.parquet, every verified
    pair with a value."""
    images, _ = _truth(hard_scene)
    pairs = pd.read_parquet(hard_scene.pairs)
    assert pairs.columns[-3:].tolist() == ["coverage", "conflict", "overlap"]
    verified = pairs[pairs["verified"]]
    assert verified[["coverage", "conflict", "overlap"]].notna().all().all()
    assert (
        verified[["coverage", "conflict", "overlap"]].apply(lambda c: c.between(0, 1)).all().all()
    )
    truth = dict(zip(images["image_id"], images["true_direction"], strict=True))
    same = verified["image_a"].map(truth) == verified["image_b"].map(truth)
    assert verified.loc[same, "coverage"].median() > verified.loc[~same, "coverage"].median()
    assert verified.loc[same, "conflict"].median() < verified.loc[~same, "conflict"].median()


def test_the_estimate_of_wrong_labels_is_in_the_marker(hard_scene: Scene) -> None:
    from doppel_data.scene import markers

    noise = markers.read(hard_scene.root, "mine-pairs")["summary"]["label_noise"]
    assert noise["rule"] == "evidence" and noise["pairs"] > 0
    assert 0 <= noise["estimate"] < 0.05  # the misfiles are out: little is left


def test_pairs_without_evidence_are_judged_by_counts_with_one_warning(
    mined_scene: Path, caplog: pytest.LogCaptureFixture
) -> None:
    images = pd.read_parquet(mined_scene / "images.parquet")
    pairs = pd.read_parquet(mined_scene / "pairs.parquet")[schemas.PAIRS.names]  # as adopted
    with caplog.at_level("WARNING"):
        out = knn.judge(
            images["image_id"].tolist(), images["direction"].tolist(), pairs, FilterConfig()
        )
    assert (out["rule"] == "margin").all() and out["doubt"].isna().all()
    warned = [r for r in caplog.records if r.levelname == "WARNING"]
    assert len(warned) == 1 and "margin rule judges this scene" in warned[0].getMessage()
    assert set(out.loc[out["flagged"], "image_id"]) == set(
        images["image_id"][images["direction"] != images["true_direction"]]
    )


@settings(max_examples=40, deadline=None)
@given(
    shift=st.tuples(st.floats(-200, 200), st.floats(-150, 150)),
    scale=st.floats(0.7, 1.4),
    drop=st.floats(0.0, 0.6),
    seed=st.integers(0, 2**16),
)
def test_pair_evidence_measures_what_the_overlap_leaves_unmatched(
    shift: tuple[float, float], scale: float, drop: float, seed: int
) -> None:
    """Two views of one textured plane, related by a known homography: with every common
    keypoint matched, full coverage and no conflict; with the matches of a band of the
    overlap dropped, the conflict rises to about that band's share of the overlap."""
    from doppel_data.colmap import evidence

    rng = np.random.default_rng(seed)
    size = (640, 480)
    h = np.array([[scale, 0, shift[0]], [0, scale, shift[1]], [0, 0, 1.0]])
    kp_a = rng.uniform([0, 0], size, (3000, 2))
    inside = evidence._mapped(kp_a, h, *size)
    if inside.sum() < 200:
        return  # too little overlap to measure
    kp_b = evidence._apply(kp_a[inside], h)
    index_a = np.flatnonzero(inside)
    full = np.c_[index_a, np.arange(len(index_a))]
    coverage, conflict, overlap = evidence.pair_evidence(kp_a, kp_b, full, h, size, size)
    assert coverage == pytest.approx(1.0) and conflict == pytest.approx(0.0, abs=1e-9)
    assert overlap == pytest.approx(inside.mean())
    xs = kp_a[index_a, 0]
    band = xs < np.quantile(xs, drop)  # the left part of the overlap goes unmatched
    kept = full[~band]
    if len(kept) < 50 or drop < 0.1:
        return
    _, conflict, _ = evidence.pair_evidence(kp_a, kp_b, kept, h, size, size)
    assert drop - 0.15 <= conflict <= drop + 0.15
