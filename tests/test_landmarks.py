"""The landmark lists: the paper's 56 scenes, the flip list, a user's list."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from doppel_data.labels.landmarks import landmarks_path, read_landmarks, read_lists
from doppel_data.scene.paths import scene_name
from doppel_data.stages.report import paper
from tests.helpers import (
    cli,
    refused,
)


@pytest.mark.parametrize(
    ("text", "says"),
    [
        (b"scene,category,split\na,synth:1,train,extra\n", "more fields"),
        (b"scene,category,split\n\xe9t\xe9,synth:1,train\n", "not UTF-8"),
    ],
)
def test_landmarks_csv_malformed(box: Path, text: bytes, says: str) -> None:
    (box / "lm.csv").write_bytes(text)
    refused(cli("build", "lm.csv", "--out", "out", cwd=box), 2, "lm.csv", says)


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
