"""The COLMAP library: databases keyed by their settings, one reader, refusals that name flags."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from doppel_data.colmap.database import Database, pair_id
from doppel_data.scene.folder import Scene
from doppel_data.stages.mine_pairs import runner as mine
from tests.helpers import run_stage


def test_other_settings_extract_again_into_a_database_of_their_own(
    mined_2048: Path, tmp_path: Path
) -> None:
    scene = Scene(tmp_path / "c")
    shutil.copytree(mined_2048, scene.root)
    before = Database(scene.database).keypoint_counts()
    run_stage("mine-pairs", mine.MineConfig(max_num_features=256), scene)
    after = Database(scene.database).keypoint_counts()
    # extracted again: no image has more features (SIFT may exceed the cap a little, as
    # one keypoint can carry two orientations)
    assert set(after) == set(before) and all(after[k] <= before[k] for k in before)
    assert sum(after.values()) < 0.8 * sum(before.values())
    assert Database(scene.database).stamp()["settings"]["max_num_features"] == 256
    kept = list(scene.colmap_dir.glob("database-*.db"))
    assert len(kept) == 1  # the 2048 one, kept aside
    # going back takes the old database back: nothing is extracted twice
    run_stage("mine-pairs", mine.MineConfig(max_num_features=2048), scene)
    assert Database(scene.database).keypoint_counts() == before


def test_reader_inlier_points_follow_pair_order(mined_2048: Path) -> None:
    db = Database(Scene(mined_2048).database)
    pairs = db.pairs()
    row = pairs.sort_values("n_inliers").iloc[-1]
    ab = db.inlier_points(row["name_a"], row["name_b"])
    ba = db.inlier_points(row["name_b"], row["name_a"])
    assert ab is not None and len(ab[0]) == row["n_inliers"]
    np.testing.assert_array_equal(ab[0], ba[1])
    ids = db.image_ids()
    assert pair_id(ids[row["name_a"]], ids[row["name_b"]]) == pair_id(
        ids[row["name_b"]], ids[row["name_a"]]
    )
    assert db.descriptors(row["name_a"]).shape == (db.keypoint_counts()[row["name_a"]], 128)


def test_a_database_a_killed_writer_left_is_read(tmp_path: Path) -> None:
    """A process killed mid-transaction leaves a hot journal; the read-only reader lets a
    writable connection roll it back first instead of failing with "attempt to write a
    readonly database" (a killed megadepth or mine-pairs run, resumed)."""
    import subprocess
    import sys

    from doppel_data.colmap.database import Database

    db = tmp_path / "database.db"
    script = (
        "import sqlite3, os, json, sys\n"
        "c = sqlite3.connect(sys.argv[1])\n"
        "c.execute('CREATE TABLE doppel_settings (key TEXT, value TEXT)')\n"
        "stamp = ('settings', json.dumps({'a': 1}))\n"
        "c.execute('INSERT INTO doppel_settings VALUES (?, ?)', stamp)\n"
        "c.commit()\n"
        "c.execute('PRAGMA cache_size = 1')\n"
        "c.execute('BEGIN')\n"
        "c.execute('CREATE TABLE big (x)')\n"
        "c.executemany('INSERT INTO big VALUES (?)', [(os.urandom(1000),) for _ in range(3000)])\n"
        "os._exit(0)\n"
    )
    subprocess.run([sys.executable, "-c", script, str(db)], check=True)
    assert Path(f"{db}-journal").exists()  # hot: the transaction never ended
    assert Database(db).stamp() == {"a": 1}
