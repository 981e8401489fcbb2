"""``remove``: a takedown leaves no pair of the removed photos in any set, the folder valid."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pandas as pd
import pytest

from doppel_data.publish.manifest import SETS
from doppel_data.scene.folder import source_id
from tests.helpers import cli, refused, rewrite_parquet


def _sets(manifest: Path) -> dict[str, pd.DataFrame]:
    return {s: pd.read_parquet(manifest / f"{s}.parquet") for s in SETS}


def _uses(df: pd.DataFrame, ids: set[str]) -> pd.Series:
    return df["image_a"].map(source_id).isin(ids) | df["image_b"].map(source_id).isin(ids)


def test_a_takedown_removes_every_pair_of_the_photos(split_dir: Path, tmp_path: Path) -> None:
    before = _sets(split_dir)
    test, flip = before["test"], before["train_flip"]
    in_test = test["image_a"].iloc[0]
    mirrored = source_id(flip.loc[flip["source"] == "flip", "image_a"].iloc[0])
    scene = flip.loc[flip["image_a"].map(source_id) == mirrored, "scene"].iloc[0]
    images = pd.read_parquet(split_dir / "data" / "scenes" / scene / "images.parquet")
    title = images.set_index("image_id").loc[mirrored, "title"]
    names = tmp_path / "takedown.txt"
    names.write_text(f"# request of 2026-12-18\n{in_test}\n{title.replace(' ', '_')}\n")
    proc = cli("remove", split_dir, "--titles", names, "--note", "request 42")
    assert proc.returncode == 0, proc.stderr
    after = _sets(split_dir)
    gone = {in_test, mirrored}
    card = json.loads((split_dir / "card.json").read_text())
    entry = card["removals"][-1]
    assert set(entry["image_ids"]) == gone and entry["note"] == "request 42"
    for s in SETS:
        assert not _uses(after[s], gone).any(), s  # mirrors of a removed photo included
        removed = entry["pairs_removed"][s] + entry["pairs_removed_to_balance"].get(s, 0)
        assert len(before[s]) - len(after[s]) == removed
        assert entry["pairs_removed"][s] == int(_uses(before[s], gone).sum())
        assert card["counts"][s]["pairs"] == len(after[s])
    assert entry["pairs_removed"]["train_flip"] > 0 and entry["pairs_removed"]["test"] > 0
    labels = after["test"].groupby(["scene", "label"]).size().unstack(fill_value=0)
    assert (labels[0] == labels[1]).all()  # test stays balanced
    assert cli("validate", split_dir).returncode == 0
    out = tmp_path / "export"
    assert cli("export", split_dir, "--out", out).returncode == 0
    credits = pd.read_csv(out / "credits.csv")
    scenes = split_dir / "data" / "scenes"
    every = pd.concat(pd.read_parquet(p) for p in scenes.glob("*/images.parquet"))
    sha1 = set(every.loc[every["image_id"].isin(gone), "sha1"])
    assert len(sha1) == 2 and not credits["sha1"].isin(sha1).any()  # mirrors carry it too
    # a removed photo put back is a problem validate names
    row = before["test"][_uses(before["test"], {in_test})].head(1)
    rewrite_parquet(split_dir / "test.parquet", lambda df: pd.concat([df, row]))
    proc = cli("validate", split_dir)
    assert proc.returncode == 1 and f"removed photo {in_test} is back" in proc.stdout + proc.stderr


def test_remove_refuses_what_names_nothing(split_dir: Path, tmp_path: Path) -> None:
    refused(cli("remove", split_dir, "--titles", tmp_path / "none.txt"), 2, "no such file")
    other = tmp_path / "other.txt"
    other.write_text("File:Not in this release.jpg\n")
    refused(cli("remove", split_dir, "--titles", other), 2, "none of its photos")


def _state(manifest: Path) -> str:
    """What a reader sees: the old sets, the new sets, or no finished folder (no marker);
    anything else (a mix of old and new sets beside a marker) is a half-applied takedown."""
    from doppel_data.scene import markers

    if markers.read(manifest, "split") is None:
        return "unfinished"
    card = json.loads((manifest / "card.json").read_text())
    counts = {s: len(pd.read_parquet(manifest / f"{s}.parquet")) for s in SETS}
    recorded = all(card["counts"][s]["pairs"] == counts[s] for s in SETS)
    return ("new" if card.get("removals") else "old") if recorded else f"mixed {counts}"


def test_a_killed_takedown_is_all_or_nothing_and_its_rerun_finishes_it(
    split_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Killed at every step of the swap (between any two renames), the folder is either the
    old sets with split's marker or no marker at all; the same remove run again completes
    the takedown and exits 0, also after a run that had finished it."""
    from doppel_data import registry
    from doppel_data.registry import swap
    from doppel_data.stages.remove import runner
    from doppel_data.stages.remove.config import RemoveConfig

    before = _sets(split_dir)
    photo = before["test"]["image_a"].iloc[0]
    names = tmp_path / "takedown.txt"
    names.write_text(f"{photo}\n")
    pristine = tmp_path / "pristine"
    shutil.copytree(split_dir, pristine, symlinks=True)
    n_steps = None
    for kill_after in range(0, 14):
        shutil.rmtree(split_dir)
        shutil.copytree(pristine, split_dir, symlinks=True)

        def killed(folder: Path, k: int = kill_after) -> None:
            names_ = sorted(p.name for p in (folder / ".doppel" / "rewrite").iterdir())
            if k == 0:
                raise KeyboardInterrupt  # before the journal: nothing decided
            swap.write_json(folder / ".doppel" / "rewrite.json", {"files": names_})
            for _, step in swap.steps(folder)[: k - 1]:
                step()
            raise KeyboardInterrupt

        with monkeypatch.context() as m:  # the run dies k renames into its swap
            m.setattr(registry, "swap_in", killed)
            with pytest.raises(KeyboardInterrupt):
                runner.run(RemoveConfig(manifest_dir=split_dir, titles=names))
        seen = _state(split_dir)
        assert seen in ("old", "unfinished", "new"), (kill_after, seen)
        n_steps = n_steps or len(swap.steps(split_dir))
        proc = cli("remove", split_dir, "--titles", names)
        assert proc.returncode == 0, (kill_after, proc.stderr)
        assert _state(split_dir) == "new", kill_after
        assert not any(_uses(df, {photo}).any() for df in _sets(split_dir).values())
        assert cli("validate", split_dir).returncode == 0
        if kill_after > (n_steps or 0) + 1:
            break
    assert n_steps and n_steps >= 6  # markers aside, six files, markers back, journal
    # once more, after a finished takedown: nothing to do, exit 0, the record kept once
    proc = cli("remove", split_dir, "--titles", names)
    assert proc.returncode == 0 and "already taken down" in proc.stderr, proc.stderr
    card = json.loads((split_dir / "card.json").read_text())
    assert len(card["removals"]) == 1


def test_a_new_split_discards_a_takedown_left_half_way(tmp_path: Path) -> None:
    """A decided swap whose run died, then split writes the folder anew: the stale staged
    files never land over split's new sets."""
    from doppel_data.registry import swap

    folder = tmp_path / "m"
    (folder / ".doppel").mkdir(parents=True)
    (folder / "test.parquet").write_text("new sets")
    staged = swap.staging(folder)
    (staged / "test.parquet").write_text("stale sets")
    swap.write_json(folder / ".doppel" / "rewrite.json", {"files": ["test.parquet"]})
    swap.discard(folder)  # what split does before it writes
    assert not swap.finish(folder)
    assert (folder / "test.parquet").read_text() == "new sets"
    assert not (folder / ".doppel" / "rewrite").exists()
