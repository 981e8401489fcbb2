"""validate: a manifest's invariants, each problem named."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from doppel_data.stages.validate import runner as validate
from tests.helpers import (
    cli,
    rewrite_parquet,
    run_stage,
    split_config,
)


def test_validate_names_each_problem(synth_dataset: Path, tmp_path: Path) -> None:
    out = run_stage("split", split_config(synth_dataset), tmp_path / "m")
    test = pd.read_parquet(out / "test.parquet")
    test.loc[0, "label"] = 1 - test.loc[0, "label"]
    test.to_parquet(out / "test.parquet")
    train = pd.read_parquet(out / "train.parquet")
    (out / "data" / "scenes").unlink()
    (out / "data" / "scenes").mkdir()
    pd.concat([train, train.iloc[:1]]).to_parquet(out / "train.parquet")
    with pytest.raises(validate.InvalidManifest) as e:
        run_stage("validate", validate.ValidateConfig(manifest_dir=out))
    text = str(e.value)
    assert "test: scene te has" in text and "(must be balanced)" in text
    assert f"train: pair {train['pair_id'].iloc[0]} is listed twice" in text
    assert "image file missing: data/scenes/" in text


def test_validate_without_label_column(dataset: Path) -> None:
    rewrite_parquet(dataset / "manifest" / "train.parquet", lambda df: df.drop(columns="label"))
    proc = cli("validate", "manifest", cwd=dataset)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert "train.parquet: column label missing" in proc.stderr


def test_validate_with_malformed_card(dataset: Path) -> None:
    (dataset / "manifest" / "card.json").write_text("{not json")
    proc = cli("validate", "manifest", cwd=dataset)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert "card.json: unreadable" in proc.stderr
