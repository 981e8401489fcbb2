"""The publish library: the manifest reader every stage shares, license families."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.helpers import (
    cli,
    refused,
    rewrite_parquet,
    snapshot,
    unchanged_outside,
)


@pytest.mark.parametrize(
    ("image_id", "lic", "artist", "why"),
    [
        ("commons:1", "CC BY-SA 4.0", "A", None),
        ("commons:2", "CC BY-SA 4.0", None, "no author recorded (cc by-sa needs one)"),
        ("commons:3", "Public domain", None, None),
        ("commons:4", "CC0", "", None),
        ("commons:5", "CC BY-NC 2.0", "A", "license cc by-nc not allowed"),
        ("commons:6", None, "A", "no license recorded"),
        ("commons:7", "Attribution only", "A", "license 'Attribution only' not known"),
        ("folder:x.jpg", "own photo", None, None),
        ("synth:s:1", "CC0", None, None),
        ("megadepth:0001:x.jpg", "MegaDepth (see its terms)", None, None),
    ],
)
def test_license_rule(image_id: str, lic: str | None, artist: str | None, why: str | None) -> None:
    from collections import namedtuple

    from doppel_data.publish.licenses import DEFAULT_LICENSES, allowed_families, refusals

    row = namedtuple("row", "image_id license artist")(image_id, lic, artist)
    assert refusals([row], allowed_families(DEFAULT_LICENSES)).get(image_id) == why


def test_manifest_path_with_dots_is_refused(dataset: Path) -> None:
    escape = "scenes/../../../../../../etc/escape.jpg"
    rewrite_parquet(dataset / "manifest" / "test.parquet", lambda df: df.assign(path_a=escape))
    proc = cli("validate", "manifest", cwd=dataset)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert escape in proc.stderr
    before = snapshot(dataset)
    proc = cli("export", "manifest", "--copy", "--out", "export", cwd=dataset)
    refused(proc, 2, "../")
    unchanged_outside(before, snapshot(dataset), "export")
    assert not (dataset / "export" / "images").exists()


@pytest.mark.parametrize(
    "args",
    [
        ["report", "manifest", "--out", "r"],
        ["compare-paper", "manifest"],
        ["matches", "manifest", "--matcher", "colmap"],
        ["export", "manifest", "--out", "e"],
        ["validate", "manifest"],
    ],
)
def test_every_reader_refuses_an_unfinished_manifest(dataset: Path, args: list[str]) -> None:
    """One rule for every stage that reads a manifest: split's marker, or one line."""
    (dataset / "manifest" / ".doppel" / "split.json").unlink()
    before = snapshot(dataset)
    refused(cli(*args, cwd=dataset), 2, "split did not finish", "doppel-data split --out")
    assert snapshot(dataset) == before


@pytest.mark.parametrize("command", ["matches", "compare-paper", "validate"])
def test_commands_on_a_folder_that_is_no_manifest(tmp_path: Path, command: str) -> None:
    args = ["--matcher", "colmap"] if command == "matches" else []
    refused(cli(command, tmp_path / "nothing", *args), 2, "nothing")


def test_a_missing_image_is_one_line_in_every_stage_that_reads_them(
    split_dir: Path, tmp_path: Path
) -> None:
    scene = (split_dir / "data" / "scenes" / "te").resolve()
    for f in (scene / "images").iterdir():
        f.unlink()
    runs = {
        "matches": cli("matches", split_dir, "--matcher", "colmap", "--cache", tmp_path / "c"),
        "report": cli("report", split_dir, "--out", tmp_path / "r"),
        "export": cli("export", split_dir, "--out", tmp_path / "e"),
        "review": cli("review", split_dir / "data" / "scenes"),
    }
    for name, proc in runs.items():
        assert proc.returncode == 2, (name, proc.stderr[-1500:])
        assert "missing, an image of scene te" in proc.stderr, (name, proc.stderr[-1500:])
        assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert not list(tmp_path.glob("c/*/*.npy")) and not (tmp_path / "e").exists()
