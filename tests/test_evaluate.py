"""``evaluate``: scikit-learn's AP and ROC AUC per scene and over the set, bootstrap intervals,
paired differences, the .npy order of a real export, the paper beside it, bad input."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sklearn.metrics import average_precision_score, roc_auc_score

from doppel_data.scoring import metrics as scoring
from tests.helpers import cli, refused

FAST = ("--resamples", "200")


def _test_set(manifest: Path) -> pd.DataFrame:
    return pd.read_parquet(manifest / "test.parquet")


def _scores(df: pd.DataFrame, strength: float, seed: int) -> np.ndarray:
    """A model that tells the labels apart with ``strength``, and ties (rounded scores)."""
    rng = np.random.default_rng(seed)
    return np.round(df["label"].to_numpy(float) * strength + rng.normal(0, 1, len(df)), 1)


def _evaluate(manifest: Path, out: Path, *predictions: Path, extra: tuple = ()) -> dict:
    args = [a for p in predictions for a in ("--predictions", p)]
    proc = cli("evaluate", manifest, *args, "--out", out, *FAST, *extra)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "## AP (points)" in proc.stdout  # the table, printed

    def refuse(name: str) -> object:
        raise ValueError(f"{name} in evaluation.json")

    return json.loads((out / "evaluation.json").read_text(), parse_constant=refuse)


def test_figures_are_scikit_learns_per_scene_and_overall(split_dir: Path, tmp_path: Path) -> None:
    test = _test_set(split_dir)
    a, b = _scores(test, 1.0, 0), _scores(test, 2.0, 1)
    pa, pb = tmp_path / "a.csv", tmp_path / "b.parquet"
    pd.DataFrame({"pair_id": test["pair_id"], "score": a}).to_csv(pa, index=False)
    # the second by image pairs, each pair in the other order
    pd.DataFrame({"image_a": test["image_b"], "image_b": test["image_a"], "score": b}).to_parquet(
        pb
    )
    got = _evaluate(split_dir, tmp_path / "ev", pa, pb)
    y = test["label"].to_numpy(int)
    for name, s in (("a", a), ("b", b), ("SIFT #matches", test["n_inliers"].to_numpy(float))):
        overall = got["overall"][name]
        assert overall["ap"]["value"] == pytest.approx(average_precision_score(y, s), abs=1e-12)
        assert overall["roc_auc"]["value"] == pytest.approx(roc_auc_score(y, s), abs=1e-12)
        assert overall["ap"]["low"] <= overall["ap"]["value"] <= overall["ap"]["high"]
        per = []
        for scene, rows in test.groupby("scene"):
            fig = got["scenes"][scene]["models"][name]
            ys, ss = rows["label"].to_numpy(int), s[rows.index.to_numpy()]
            assert fig["ap"]["value"] == pytest.approx(average_precision_score(ys, ss), abs=1e-12)
            assert fig["roc_auc"]["value"] == pytest.approx(roc_auc_score(ys, ss), abs=1e-12)
            per.append(fig["ap"]["value"])
        assert got["mean_over_scenes"][name]["ap"]["value"] == pytest.approx(np.mean(per))
    # the paired difference of the second against the first, with its interval
    diff = got["differences"]["mean_over_scenes"]["b"]["ap"]
    mean = got["mean_over_scenes"]
    assert diff["value"] == pytest.approx(mean["b"]["ap"]["value"] - mean["a"]["ap"]["value"])
    assert diff["low"] <= diff["value"] <= diff["high"]
    assert diff["excludes_zero"] == (diff["low"] > 0 or diff["high"] < 0)
    # what it scores is recorded, and the same seed gives the same intervals
    card = (split_dir / "card.json").read_bytes()
    import hashlib

    assert got["manifest"]["card_sha256"] == hashlib.sha256(card).hexdigest()
    assert got["predictions"][0]["sha256"] == hashlib.sha256(pa.read_bytes()).hexdigest()
    again = _evaluate(split_dir, tmp_path / "ev2", pa, pb)
    assert again["overall"]["a"]["ap"] == got["overall"]["a"]["ap"]
    assert (tmp_path / "ev" / "evaluation.md").read_text().startswith("# Evaluation of the test")
    assert (tmp_path / "ev" / "curves" / "overall.png").is_file()


def test_npy_scores_follow_the_order_of_a_real_export(split_dir: Path, tmp_path: Path) -> None:
    """Scores in the order of pairs_metadata/test_pairs.npy, as the official test.py writes
    them, score the same pairs as the same scores keyed by pair id."""
    export = tmp_path / "export"
    proc = cli("export", split_dir, "--format", "doppelgangers", "--out", export)
    assert proc.returncode == 0, proc.stderr[-2000:]
    order = export / "pairs_metadata" / "test_pairs.npy"
    rows = np.load(order, allow_pickle=True)
    test = _test_set(split_dir)
    by_id = dict(zip(test["pair_id"], _scores(test, 1.5, 3), strict=True))
    # the pair of each row, found by its label and SIFT count as well as its names
    from doppel_data.publish.manifest import image_name

    names = {
        (image_name(r.path_a, r.image_a), image_name(r.path_b, r.image_b)): r.pair_id
        for r in test.itertuples()
    }
    ids = [names[(str(r[0]), str(r[1]))] for r in rows]
    assert [int(r[2]) for r in rows] == test.set_index("pair_id").loc[ids, "label"].tolist()
    shuffled = np.array([by_id[i] for i in ids])
    np.save(tmp_path / "scores.npy", shuffled)
    pd.DataFrame({"pair_id": list(by_id), "score": list(by_id.values())}).to_csv(
        tmp_path / "scores.csv", index=False
    )
    npy = _evaluate(split_dir, tmp_path / "e1", tmp_path / "scores.npy", extra=("--order", order))
    csv = _evaluate(split_dir, tmp_path / "e2", tmp_path / "scores.csv")
    assert npy["overall"]["scores"]["ap"] == csv["overall"]["scores"]["ap"]
    assert npy["scenes"] == csv["scenes"]
    # a wrong length is refused
    np.save(tmp_path / "short.npy", shuffled[:-1])
    refused(
        cli(
            "evaluate",
            split_dir,
            "--predictions",
            tmp_path / "short.npy",
            "--order",
            order,
            "--out",
            tmp_path / "bad",
        ),
        2,
        "scores, but --order",
    )
    assert not (tmp_path / "bad").exists()


def test_the_paper_stands_beside_a_scene_it_names(split_dir: Path, tmp_path: Path) -> None:
    test = _test_set(split_dir)
    scene = sorted(test["scene"].unique())[0]
    listed = pd.read_csv(split_dir / "landmarks.csv", dtype=str)
    listed["paper_name"] = np.where(
        listed["scene"] == scene, "Alexander Nevsky Cathedral, Łódź", ""
    )
    listed.to_csv(split_dir / "landmarks.csv", index=False)
    pred = tmp_path / "p.csv"
    pd.DataFrame({"pair_id": test["pair_id"], "score": _scores(test, 1, 0)}).to_csv(
        pred, index=False
    )
    got = _evaluate(split_dir, tmp_path / "ev", pred)
    assert got["paper"] == {
        scene: {
            "paper_name": "Alexander Nevsky Cathedral, Łódź",
            "ap_doppelgangers": 89.5,
            "ap_sift_n": 72.7,
        }
    }
    table = (tmp_path / "ev" / "evaluation.md").read_text()
    assert f"| {scene} |" in table and "| 89.5 | 72.7 |" in table


BAD = {
    "missing": (lambda t: t.iloc[1:], "have no prediction (for example"),
    "unknown id": (lambda t: pd.concat([t, t.head(1).assign(pair_id="nope")]), "not in the set"),
    "twice": (
        lambda t: pd.concat([t, t.head(1).assign(score=t["score"].iloc[0] + 1)]),
        "predicted twice with different scores",
    ),
    "nan": (lambda t: t.assign(score=[math.nan, *t["score"].iloc[1:]]), "not finite"),
    "inf": (lambda t: t.assign(score=[math.inf, *t["score"].iloc[1:]]), "not finite"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_predictions_are_one_line_and_nothing_is_written(
    split_dir: Path, tmp_path: Path, case: str
) -> None:
    test = _test_set(split_dir)
    table = pd.DataFrame({"pair_id": test["pair_id"], "score": _scores(test, 1, 0)})
    edit, words = BAD[case]
    pred = tmp_path / "p.csv"
    edit(table).to_csv(pred, index=False)
    out = tmp_path / "ev"
    refused(cli("evaluate", split_dir, "--predictions", pred, "--out", out), 2, words)
    assert not out.exists()
    if case == "missing":  # scored without it, and said
        got = _evaluate(split_dir, out, pred, extra=("--allow-missing",))
        assert got["pairs_scored"] == len(test) - 1 and got["predictions"][0]["missing"] == 1


def test_an_image_pair_not_in_the_set_is_refused(split_dir: Path, tmp_path: Path) -> None:
    test = _test_set(split_dir)
    pred = tmp_path / "p.csv"
    rows = pd.DataFrame({"image_a": test["image_a"], "image_b": test["image_b"], "score": 1.0})
    pd.concat(
        [rows, pd.DataFrame({"image_a": ["x:1"], "image_b": ["x:2"], "score": [0.5]})]
    ).to_csv(pred, index=False)
    refused(
        cli("evaluate", split_dir, "--predictions", pred, "--out", tmp_path / "ev"),
        2,
        "image pairs are not in the set (for example x:1 x:2)",
    )


def test_a_scene_of_one_label_has_no_figure_and_no_nan() -> None:
    y = np.array([1, 1, 1, 0, 1, 0])
    scene = np.array(["one", "one", "one", "two", "two", "two"])
    s = np.array([[0.9, 0.8, 0.7, 0.1, 0.6, 0.3]])
    reps = scoring.bootstrap(scene, y, s, 50, 0)
    assert scoring.point(y[:3], s[0, :3]) == {"ap": None, "roc_auc": None}
    assert np.isnan(reps.scenes["one"]["roc_auc"]).all()
    assert scoring.interval(reps.scenes["one"]["roc_auc"][0]) == (None, None)
    assert np.isfinite(reps.mean["ap"]).all()  # the mean over scenes skips it


@settings(max_examples=200, deadline=None)
@given(
    labels=st.lists(st.integers(0, 1), min_size=2, max_size=60),
    data=st.data(),
)
def test_the_bootstraps_ap_and_auc_are_scikit_learns(labels: list[int], data) -> None:
    """Any labels and scores, ties included: the fast figures equal scikit-learn's."""
    y = np.array(labels)
    s = np.array(data.draw(st.lists(st.integers(0, 5), min_size=len(y), max_size=len(y))), float)
    if y.sum() == 0:
        assert math.isnan(scoring.average_precision(y, s))
        return
    assert scoring.average_precision(y, s) == pytest.approx(
        average_precision_score(y, s), abs=1e-12
    )
    if 0 < y.sum() < len(y):
        assert scoring.roc_auc(y, s) == pytest.approx(roc_auc_score(y, s), abs=1e-12)


def test_a_matchers_files_stand_beside_as_a_baseline(split_dir: Path, tmp_path: Path) -> None:
    """With match files for the set (``matches --matcher colmap``), that matcher's #matches,
    as the report computes them, is scored beside the model."""
    proc = cli("matches", split_dir, "--matcher", "colmap", "--cache", tmp_path / "cache")
    assert proc.returncode == 0, proc.stderr[-2000:]
    test = _test_set(split_dir)
    pred = tmp_path / "p.csv"
    pd.DataFrame({"pair_id": test["pair_id"], "score": _scores(test, 1, 0)}).to_csv(
        pred, index=False
    )
    got = _evaluate(split_dir, tmp_path / "ev", pred)
    from doppel_data.publish.match_counts import counts, match_index

    files = match_index(split_dir, "colmap", test)
    n = counts(test, files, "colmap")["n_matches"].to_numpy(float)
    y = test["label"].to_numpy(int)
    assert got["overall"]["colmap #matches"]["ap"]["value"] == pytest.approx(
        average_precision_score(y, n), abs=1e-12
    )
    assert "colmap #matches" in (tmp_path / "ev" / "evaluation.md").read_text()


def test_the_report_shows_the_same_beside_its_baselines(split_dir: Path, tmp_path: Path) -> None:
    test = _test_set(split_dir)
    pred = tmp_path / "p.csv"
    pd.DataFrame({"pair_id": test["pair_id"], "score": _scores(test, 1, 0)}).to_csv(
        pred, index=False
    )
    proc = cli("report", split_dir, "--predictions", pred, "--out", tmp_path / "r")
    assert proc.returncode == 0, proc.stderr[-2000:]
    shown = json.loads((tmp_path / "r" / "report.json").read_text())["predictions"]
    alone = _evaluate(split_dir, tmp_path / "ev", pred, extra=("--resamples", "1000"))
    assert shown["overall"]["p"] == alone["overall"]["p"]  # the same figures and intervals
    assert "Predictions on the test set" in (tmp_path / "r" / "index.html").read_text()
    bad = tmp_path / "bad.csv"
    pd.DataFrame({"pair_id": ["nope"], "score": [1.0]}).to_csv(bad, index=False)
    refused(cli("report", split_dir, "--predictions", bad, "--out", tmp_path / "r2"), 2, "nope")
    assert not (tmp_path / "r2").exists()
