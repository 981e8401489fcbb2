"""The small sources: import-folder and synth, and the paths they must not leave."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from PIL import Image

from doppel_data.stages.sources import synth
from tests.helpers import (
    cli,
    describe_their_files,
    jpeg,
    refused,
    run_stage,
    snapshot,
    unchanged_outside,
)


@pytest.mark.parametrize(
    ("scene", "says"),
    [
        ("../../esc", "'../../esc'"),
        ("/abs-scene", "'/abs-scene'"),
        ("", "empty"),
        ("..", "'..'"),
        (".hidden", "'.hidden'"),
    ],
)
def test_import_scene_name_cannot_leave_out(box: Path, scene: str, says: str) -> None:
    before = snapshot(box)
    proc = cli("import-folder", "photos", "--scene", scene, "--out", "A/B/out", cwd=box)
    refused(proc, 2, "--scene", says)
    unchanged_outside(before, snapshot(box), "A/B/out")
    assert not (box / "A" / "B" / "out").exists()


def test_import_links_fifos_and_caps(box: Path) -> None:
    """Links out of ROOT, dangling links, FIFOs and /dev/zero are refused one by one."""
    outside = jpeg(box / "secret" / "private.jpg", 3)
    north = box / "photos" / "north"
    (north / "out.jpg").symlink_to(outside)
    (north / "dangling.jpg").symlink_to(box / "nowhere.jpg")
    (north / "zero.jpg").symlink_to("/dev/zero")
    os.mkfifo(north / "fifo.jpg")
    (north / "inside.jpg").symlink_to(north / "n1.jpg")
    (box / "photos" / "south" / "big.jpg").write_bytes(b"\xff" * 2_000_001)
    before = snapshot(box)
    proc = cli(
        "import-folder",
        "photos",
        "--scene",
        "s",
        "--max-mb",
        2,
        "--out",
        "out",
        cwd=box,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    unchanged_outside(before, snapshot(box), "out")
    rows = pd.read_parquet(box / "out" / "s" / "images.parquet").set_index("title")
    reasons = rows["reason"].to_dict()
    assert "outside the import root" in reasons["north/out.jpg"]
    assert "dangling" in reasons["north/dangling.jpg"]
    assert "outside the import root" in reasons["north/zero.jpg"]
    assert "not a regular file" in reasons["north/fifo.jpg"]
    assert "byte cap" in reasons["south/big.jpg"]
    assert rows.loc["north/inside.jpg", "status"] == "ok"
    assert rows.loc["north/n1.jpg", "status"] == "ok"
    private = hashlib.sha1(outside.read_bytes()).hexdigest()
    assert private not in set(rows["sha1"].dropna())


def test_webp_is_converted_on_import(box: Path) -> None:
    rng = np.random.default_rng(4)
    img = Image.fromarray(rng.integers(0, 255, (40, 50, 3), dtype=np.uint8))
    img.save(box / "photos" / "north" / "w.webp", "WEBP", lossless=True)
    proc = cli("import-folder", "photos", "--scene", "s", "--out", "out", cwd=box)
    assert proc.returncode == 0, proc.stderr
    rows = pd.read_parquet(box / "out" / "s" / "images.parquet").set_index("title")
    row = rows.loc["north/w.webp"]
    assert row["status"] == "ok" and row["local_path"].endswith(".png")
    assert describe_their_files(box / "out" / "s" / "images.parquet") == 3  # the PNG too
    with Image.open(box / "out" / "s" / row["local_path"]) as stored:
        assert stored.format == "PNG"
        assert np.array_equal(np.asarray(stored.convert("RGB")), np.asarray(img))


def test_synth_is_deterministic(tmp_path: Path) -> None:
    a = run_stage(
        "synth", synth.SynthConfig(scene="s", seed=5, views=2, difficulty=0.0), tmp_path / "a"
    )
    b = run_stage(
        "synth", synth.SynthConfig(scene="s", seed=5, views=2, difficulty=0.0), tmp_path / "b"
    )
    assert (a / "images.parquet").read_bytes() == (b / "images.parquet").read_bytes()
