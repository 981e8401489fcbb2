"""The paper's dataset: its landmark list, its figures beside ours, its split rules."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from sklearn.metrics import average_precision_score

from doppel_data.labels.landmarks import landmarks_path, read_landmarks, read_lists
from doppel_data.scene.paths import scene_name
from doppel_data.stages.report import paper


def cli(*args: object, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "doppel_data.cli", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=900,
    )


def test_landmarks_name_all_56_paper_scenes_with_their_splits() -> None:
    rows = read_landmarks(None)
    figures = {s["paper_name"]: s["split"] for s in paper.scenes()}
    assert len(figures) == 56 and sum(v == "test" for v in figures.values()) == 16
    assert {r["paper_name"]: r["split"] for r in rows} == figures
    assert {r["category_source"] for r in rows} <= {"paper", "known", "guess"}
    test_ap = [s for s in paper.scenes() if s["split"] == "test"]
    assert all(s["ap_sift_n"] is not None and s["ap_sift_pct"] is not None for s in test_ap)
    mean = np.mean([s["ap_sift_n"] for s in test_ap])
    assert abs(mean - paper.BASELINES["matches"]["ap"]) < 0.1  # the figures typed in agree


def test_flip_list_is_training_only_with_provenance() -> None:
    path = landmarks_path(None, "landmarks_flip.csv")
    with open(path, encoding="utf-8", newline="") as f:
        flip = list(csv.DictReader(f))
    assert len(flip) >= 100
    assert {r["split"] for r in flip} == {"train"}
    assert {r["found_by"] for r in flip} <= {"discover", "knowledge"}
    assert {r["category_source"] for r in flip} <= {"paper", "known", "guess"}
    for r in flip:
        scene_name(r["scene"])
    both = read_lists(None, None, packaged_flip=True)
    assert len(both) == 56 + len(flip) and len({r["scene"] for r in both}) == len(both)
    main_names = {r["paper_name"] for r in read_landmarks(None)}
    assert not {r["category"] for r in flip} & {r["category"] for r in read_landmarks(None)}
    assert main_names  # no flip row is one of the paper's named scenes (by category)


@pytest.fixture(scope="module")
def beside(synth_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> dict:
    """The synth dataset split with a list that names te and ta after paper scenes, and its
    report (read-only: both tests only read them)."""
    tmp_path = tmp_path_factory.mktemp("beside")
    lm = tmp_path / "lm.csv"
    lm.write_text(
        "scene,paper_name,category,split\nte,Berlin Cathedral,synth:3,test\n"
        "ta,Taj Mahal,synth:1,train\ntb,,synth:2,train\n"
    )
    manifest = tmp_path / "m"
    proc = cli("split", "--scenes", synth_dataset / "scenes", "--landmarks", lm, "--out", manifest)
    assert proc.returncode == 0, proc.stderr
    proc = cli("report", manifest, "--out", tmp_path / "r")
    assert proc.returncode == 0, proc.stderr
    report = json.loads((tmp_path / "r" / "report.json").read_text())
    return {"manifest": manifest, "report": report, "dir": tmp_path / "r"}


def test_report_puts_every_scene_beside_the_paper(beside: dict) -> None:
    cmp = beside["report"]["paper"]
    rows = {r["paper_name"] or r["scene"]: r for r in cmp["scenes"]}
    test = pd.read_parquet(beside["manifest"] / "test.parquet")
    te = test[test["scene"] == "te"]
    inliers = te["n_inliers"].to_numpy(float)
    y = te["label"].to_numpy(int)
    kp = np.minimum(te["n_kp_a"], te["n_kp_b"]).to_numpy(float)
    row = rows["Berlin Cathedral"]
    assert row["scene"] == "te" and row["status"] == "ok" and row["pairs"] == len(te)
    assert row["mean"] == pytest.approx(inliers.mean(), abs=1e-3)
    assert row["p95"] == pytest.approx(np.percentile(inliers, 95), abs=1e-3)
    assert row["ap_matches"] == pytest.approx(100 * average_precision_score(y, inliers), abs=1e-3)
    assert row["ap_ratio"] == pytest.approx(
        100 * average_precision_score(y, inliers / kp), abs=1e-3
    )
    assert (row["paper_mean"], row["paper_p95"], row["paper_ap_matches"]) == (77, 372, 91.8)
    assert rows["Taj Mahal"]["status"] == "ok" and rows["Taj Mahal"]["paper_ap_matches"] is None
    assert rows["tb"]["status"] == "not in paper"
    assert sum(r["status"] == "missing" for r in cmp["scenes"]) == 54
    totals = {r["figure"]: r for r in cmp["totals"]}
    assert totals["test_pairs"]["ours"] == len(test) and totals["test_scenes"]["ours"] == 1
    assert totals["train_flip_pairs"]["ours"] == len(
        pd.read_parquet(beside["manifest"] / "train_flip.parquet")
    )
    md = (beside["dir"] / "report.md").read_text()
    page = (beside["dir"] / "index.html").read_text()
    cells = [
        "test",
        "Berlin Cathedral",
        "te",
        "ok",
        str(len(te)),
        f"{inliers.mean():.1f}",
        "77.0",
        f"{np.percentile(inliers, 95):.1f}",
        "372.0",
    ]
    assert "| " + " | ".join(cells) + " |" in md
    assert "<td>" + "</td><td>".join(cells) + "</td>" in page
    assert "| train | - | tb | not in paper |" in md
    assert md.count("| missing |") == 54


def test_compare_paper_lists_each_difference(beside: dict) -> None:
    proc = cli("compare-paper", beside["manifest"])
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines == beside["report"]["paper"]["differences"]
    assert "test_scenes: 1 vs paper 16" in lines
    assert "train scene tb: not a scene of the paper" in lines
    assert "test scene Florence Cathedral: missing (no pairs of ours)" in lines
    assert sum(ln.endswith("missing (no pairs of ours)") for ln in lines) == 54


PAPER_TEST = [s["paper_name"] for s in paper.scenes() if s["split"] == "test"]


@pytest.mark.slow
def test_a_paper_shaped_build_follows_the_split_rules(tmp_path: Path) -> None:
    """16 test scenes named after the paper's and a few training ones, synth, small caps."""
    rows = [(f"t{i:02d}", name, f"synth:{i}", "test") for i, name in enumerate(PAPER_TEST)]
    rows += [(f"r{i}", "", f"synth:{100 + i}", "train") for i in range(3)]
    with open(tmp_path / "lm.csv", "w", encoding="utf-8", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["scene", "paper_name", "category", "split"])
        writer.writerows(rows)
    (tmp_path / "b.toml").write_text(
        "[synth]\nviews = 5\nmislabel = 0\ndifficulty = 0.0\n"
        "[colmap]\nmax_num_features = 1024\n[split]\n"
        "max_pairs = 12\ntest_pairs = 120\n"
        '[matches]\nmatcher = "colmap"\n'
    )
    proc = cli("build", "lm.csv", "--config", "b.toml", "--out", "out", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    m = tmp_path / "out" / "manifest"
    test = pd.read_parquet(m / "test.parquet")
    assert test["scene"].nunique() == 16 and set(test["source"]) == {"natural"}
    per_scene = test.groupby(["scene", "label"]).size().unstack(fill_value=0)
    assert (per_scene[0] == per_scene[1]).all()
    assert len(test) <= 120 and per_scene.sum(axis=1).nunique() <= 2  # an even share each
    for s in ("train", "train_flip"):
        df = pd.read_parquet(m / f"{s}.parquet")
        assert df.groupby("scene").size().max() <= 12
        assert not set(df["scene"]) & set(test["scene"])
    index = pd.read_parquet(m / "matches_colmap.parquet")  # the build's [matches] step
    assert set(index.loc[index["set"] == "test", "pair_id"]) == set(test["pair_id"])
    assert all(Path(f).is_file() for f in index["file"])
    out = cli("compare-paper", m).stdout.splitlines()
    assert not any(ln.startswith("test_scenes:") for ln in out)
    assert not any("missing" in ln and ln.startswith("test scene") for ln in out)


def test_flip_list_refuses_test_rows_and_repeated_scenes(tmp_path: Path) -> None:
    from doppel_data.errors import UsageError

    main = tmp_path / "main.csv"
    main.write_text("scene,category,split\na,synth:1,test\n")
    flip = tmp_path / "flip.csv"
    flip.write_text("scene,category,split\nb,synth:2,test\n")
    with pytest.raises(UsageError, match="training scenes only"):
        read_lists(main, flip, packaged_flip=False)
    flip.write_text("scene,category,split\na,synth:2,train\n")
    with pytest.raises(UsageError, match="also in"):
        read_lists(main, flip, packaged_flip=False)
    flip.write_text("scene,category,split\nb,synth:2,train\n")
    assert [r["scene"] for r in read_lists(main, flip, packaged_flip=False)] == ["a", "b"]
    assert [r["scene"] for r in read_lists(main, None, packaged_flip=False)] == ["a"]
