"""The registry's lifecycle: a run locks its folder, sets its old marker aside, and writes its
marker last; a run stopped half-way leaves no marker beside half-new files."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from doppel_data.scene import markers
from doppel_data.stages.split import runner as split_runner
from tests.helpers import (
    cli,
    made_before_writers_kept_hashes,
    refused,
    run_stage,
    snapshot,
    split_config,
)
from tests.test_scene import hold


def test_a_split_stopped_half_way_leaves_no_marker(
    dataset: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A split rerun into a finished manifest folder, stopped after its sets are written:
    what a kill there leaves is the new sets with no marker, so validate (and report, export,
    matches) refuse the folder until split runs again."""
    manifest = dataset / "manifest"
    old = markers.read(manifest, "split")
    assert old is not None
    seen: dict[str, object] = {}

    def stopped(out_dir: Path, *args: object, **kw: object) -> None:
        seen["marker"] = markers.read(out_dir, "split")  # the state a SIGKILL here leaves
        seen["sets"] = (out_dir / "train.parquet").is_file()
        raise KeyboardInterrupt

    monkeypatch.setattr(split_runner, "write_card", stopped)
    with pytest.raises(KeyboardInterrupt):
        run_stage("split", split_config(dataset, max_pairs=7), manifest)
    assert seen == {"marker": None, "sets": True}
    assert markers.read(manifest, "split") is None
    assert not list((manifest / ".doppel").glob("*.previous"))  # nothing said done
    refused(cli("validate", manifest), 2, "split did not finish")
    monkeypatch.undo()
    run_stage("split", split_config(dataset), manifest)  # run again: done again
    assert markers.read(manifest, "split") is not None
    assert cli("validate", manifest).returncode == 0


def test_split_keeps_its_hash_cache_outside_the_scenes(dataset: Path, tmp_path: Path) -> None:
    """split reads the scenes and writes only its manifest folder and, for scenes made
    before their photos' hashes were kept in them, its dHash cache."""
    before = snapshot(dataset / "scenes")
    config = dataclasses.replace(split_config(dataset), hash_cache=tmp_path / "cache")
    run_stage("split", config, dataset / "m2")
    assert snapshot(dataset / "scenes") == before and not (tmp_path / "cache").exists()
    made_before_writers_kept_hashes(dataset / "scenes")
    before = snapshot(dataset / "scenes")
    out = run_stage("split", config, dataset / "m3")
    assert (tmp_path / "cache" / "dhash-v1.parquet").is_file()
    assert not (out / ".doppel" / "phash.parquet").exists()
    assert snapshot(dataset / "scenes") == before


def test_matches_waits_for_the_manifests_lock_and_marks_what_it_wrote(
    split_dir: Path, tmp_path: Path
) -> None:
    """While another stage writes the manifest folder, matches is refused (one line, exit 2,
    nothing written) or waits with --wait; what it writes carries its own marker."""
    index = split_dir / "matches_colmap.parquet"
    args = ("matches", split_dir, "--matcher", "colmap", "--cache", tmp_path / "cache")
    holder = hold(split_dir, 8)
    refused(cli(*args), 2, "being written by", "--wait")
    assert not index.exists() and not (tmp_path / "cache").exists()
    proc = cli(*args, "--wait")
    assert proc.returncode == 0, proc.stderr
    assert holder.wait() == 0
    marker = markers.read(split_dir, "matches-colmap")
    assert marker is not None and index.is_file()
    assert marker["summary"]["pairs"] > 0
