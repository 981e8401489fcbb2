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


@pytest.fixture(scope="module")
def reported(synth_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("report")
    config = split.SplitConfig(
        scenes=synth_dataset / "scenes", landmarks=synth_dataset / "landmarks.csv"
    )
    manifest = split.run(config, root / "manifest")
    index = report.run(report.ReportConfig(manifest_dir=manifest, sheet_pairs=3), root / "report")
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
    index = report.run(report.ReportConfig(manifest_dir=one), tmp_path / "report")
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
