"""report: numbers equal an independent recomputation, and the page renders in Chromium."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from sklearn.metrics import average_precision_score, roc_auc_score

from doppel_data.stages.report import runner as report
from doppel_data.stages.split import runner as split
from tests.browser import chromium
from tests.helpers import cli, run_stage


@pytest.fixture(scope="module")
def reported(synth_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("report")
    config = split.SplitConfig(
        scenes=synth_dataset / "scenes", landmarks=synth_dataset / "landmarks.csv"
    )
    manifest = run_stage("split", config, root / "manifest")
    index = run_stage(
        "report", report.ReportConfig(manifest_dir=manifest, sheet_pairs=3), root / "report"
    )
    return manifest, index


def test_numbers_equal_an_independent_recomputation(reported: tuple[Path, Path]) -> None:
    manifest, index = reported
    data = json.loads((index.parent / "report.json").read_text())
    for s in ("train", "train_flip", "test"):
        df = pd.read_parquet(manifest / f"{s}.parquet")
        got = data["sets"][s]
        assert got["totals"]["pairs"] == len(df)
        assert got["totals"]["negatives"] == int((df["label"] == 0).sum())
        assert got["totals"]["images"] == len(set(df["image_a"]) | set(df["image_b"]))
        assert got["totals"]["p95_matches"] == pytest.approx(
            np.percentile(df["n_inliers"], 95), abs=1e-3
        )
        aps, aucs = [], []
        for scene, g in df.groupby("scene"):
            assert got["scenes"][scene]["pairs"] == len(g)
            assert got["scenes"][scene]["mean_matches"] == pytest.approx(
                g["n_inliers"].mean(), abs=1e-3
            )
            if g["label"].nunique() == 2:
                y = g["label"].astype(int)
                aps.append(100 * average_precision_score(y, g["n_inliers"]))
                aucs.append(100 * roc_auc_score(y, g["n_inliers"]))
                ratio = g["n_inliers"] / np.minimum(g["n_kp_a"], g["n_kp_b"])
                scene_ratio = got["baselines"]["ratio"]["per_scene"][scene]
                assert scene_ratio["ap"] == pytest.approx(
                    100 * average_precision_score(y, ratio), abs=1e-3
                )
        assert got["baselines"]["matches"]["ap_mean"] == pytest.approx(np.mean(aps), abs=1e-3)
        assert got["baselines"]["matches"]["roc_auc_mean"] == pytest.approx(np.mean(aucs), abs=1e-3)
    assert data["paper_baselines"]["matches"]["ap"] == 83.4
    card = json.loads((manifest / "card.json").read_text())
    written = pd.concat([pd.read_parquet(manifest / f"{s}.parquet") for s in ("train", "test")])
    for scene in ("ta", "tb", "te"):  # the filter's word on each scene, by rule
        votes = pd.read_parquet(manifest / "data" / "scenes" / scene / "suspicious.parquet")
        images = pd.read_parquet(manifest / "data" / "scenes" / scene / "images.parquet")
        truth = dict(zip(images["image_id"], images["true_direction"], strict=True))
        mine = written[written["scene"] == scene]
        same = (mine["image_a"].map(truth) == mine["image_b"].map(truth)).astype(int)
        estimates = [
            s["scenes"][scene] for s in card["label_noise"].values() if scene in s["scenes"]
        ]
        assert data["filter"][scene] == {
            "judged": len(votes),
            "flagged": int(votes["flagged"].sum()),
            "rule": "evidence",
            "estimated_wrong": pytest.approx(
                sum(e["estimate"] * e["pairs"] for e in estimates)
                / sum(e["pairs"] for e in estimates)
            ),
            "true_wrong": pytest.approx(float((same != mine["label"]).mean())),
        }
        assert 0 <= data["filter"][scene]["estimated_wrong"] <= 1
    assert "Images flagged by the mislabel filter, by rule" in index.read_text()


def test_every_image_the_page_names_exists(reported: tuple[Path, Path]) -> None:
    _, index = reported
    text = index.read_text()
    srcs = re.findall(r"<img src='([^']+)'", text)
    assert len(srcs) >= 10 and "http" not in "".join(srcs)
    assert all((index.parent / s).is_file() for s in srcs)
    assert "hard_negatives_test.png" in text and (index.parent / "report.md").is_file()
    assert "sheets/flagged.png" in text  # the planted mislabels, beside their neighbours


def test_a_single_label_manifest_reports_undefined_ap(
    reported: tuple[Path, Path], tmp_path: Path
) -> None:
    manifest, _ = reported
    one = tmp_path / "manifest"
    shutil.copytree(manifest, one, symlinks=True)
    for s in split.SETS:
        df = pd.read_parquet(one / f"{s}.parquet")
        df[df["label"] == 1].to_parquet(one / f"{s}.parquet")
    index = run_stage("report", report.ReportConfig(manifest_dir=one), tmp_path / "report")
    data = json.loads((index.parent / "report.json").read_text())
    assert data["sets"]["test"]["baselines"]["matches"]["ap_mean"] is None
    assert "undefined (one label)" in index.read_text()


@pytest.mark.browser
def test_page_opens_in_headless_chromium_without_broken_images(
    reported: tuple[Path, Path], tmp_path: Path
) -> None:
    _, index = reported
    with chromium(tmp_path / "profile") as browser:
        browser.get(index.resolve().as_uri())
        script = (
            "return Array.from(document.images).map(i => "
            "[i.getAttribute('src'), i.complete && i.naturalWidth > 0]);"
        )
        images = browser.run(script)
        title = browser.title()
    assert title == "Dataset report"
    assert len(images) >= 10
    assert [src for src, ok in images if not ok] == []


def test_report_gives_each_matchers_baselines_beside_the_papers(
    split_dir: Path, tmp_path: Path
) -> None:
    """The COLMAP files' #matches (conf > 0.8 and F-RANSAC) are COLMAP's verified matches or
    fewer, so their AP is the manifest's SIFT baseline, near enough; SuperGlue and D2-Net
    appear as the paper's only."""
    assert (
        cli("matches", split_dir, "--matcher", "colmap", "--cache", tmp_path / "c").returncode == 0
    )
    proc = cli("report", split_dir, "--out", tmp_path / "r")
    assert proc.returncode == 0, proc.stderr[-2000:]
    import json

    report = json.loads((tmp_path / "r" / "report.json").read_text())
    colmap = report["matchers"]["colmap"]
    sift = report["sets"]["test"]["baselines"]["matches"]
    assert colmap["paper"]["ap_matches"] == 83.4 and colmap["paper"]["ap_ratio"] == 81.2
    assert set(colmap["per_scene"]) == set(sift["per_scene"])
    assert abs(colmap["mean"]["ap_matches"] - sift["ap_mean"]) <= 10
    assert report["matchers"]["superglue"]["mean"] is None
    assert report["matchers"]["superglue"]["paper"]["ap_matches"] == 79.6
    assert "loftr" not in report["matchers"]  # no files: not shown as ours
    text = (tmp_path / "r" / "report.md").read_text()
    assert "| colmap | " in text and "| superglue (paper only) |" in text
    from doppel_data.publish.match_counts import verified

    rng = np.random.default_rng(0)
    pts = rng.uniform(0, 500, (60, 2))
    assert verified(pts, pts + 3.0, np.ones(60)) == 60  # a translation: every match fits
    assert verified(pts, pts + 3.0, np.full(60, 0.5)) == 0  # none confident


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
    # the dataset's own sets lead; most of the paper's scenes are missing, so they are folded
    assert page.index("<h2>Set test</h2>") < page.index("Totals beside the paper")
    summary = "<details><summary>54 of the paper&#x27;s 56 scenes are not in this dataset"
    folded = page[page.index(summary) : page.index("</details>")]
    assert folded.count("<td>missing</td>") == 54 and "<td>ok</td>" not in folded


def test_compare_paper_lists_each_difference(beside: dict) -> None:
    proc = cli("compare-paper", beside["manifest"])
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines == beside["report"]["paper"]["differences"]
    assert "test_scenes: 1 vs paper 16" in lines
    assert "train scene tb: not a scene of the paper" in lines
    assert "test scene Florence Cathedral: missing (no pairs of ours)" in lines
    assert sum(ln.endswith("missing (no pairs of ours)") for ln in lines) == 54
