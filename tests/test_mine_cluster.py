"""``mine-pairs --executor ray`` on a real local cluster (three Ray nodes of one CPU each):
the pairs and verdicts of a local run, with a worker SIGKILLed mid-shard and with the driver
killed half-way, while the driver itself spends a fraction of a local run's CPU."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

import pandas as pd
import pytest

from tests.helpers import ENV, cli, command, refused

ray = pytest.importorskip("ray", reason="Ray is an optional extra (pip install doppel-data[ray])")
pytestmark = pytest.mark.slow


_CPU: dict[int, float] = {}  # CPU seconds of each process reaped by _drain


def _timed(args: list, timeout: float = 300) -> tuple[subprocess.CompletedProcess, float]:
    """``doppel-data ARGS`` to its end, and the CPU seconds its own process used (the
    cluster's workers are the raylets' children, not its)."""
    proc = subprocess.Popen(
        command(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, **ENV},
    )  # fmt: skip
    out, err = _drain(proc, timeout)
    return subprocess.CompletedProcess(args, proc.returncode, out, err), _CPU[proc.pid]


def _drain(proc: subprocess.Popen, timeout: float) -> tuple[str, str]:
    """Its output, read to the end, then the process reaped with its resource usage."""
    import threading

    chunks: dict[str, str] = {}

    def read(name: str, stream) -> None:
        chunks[name] = stream.read()

    readers = [
        threading.Thread(target=read, args=(n, s))
        for n, s in (("out", proc.stdout), ("err", proc.stderr))
    ]
    for r in readers:
        r.start()
    deadline = time.monotonic() + timeout
    while True:
        pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
        if pid:
            break
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.05)
    proc.returncode = os.waitstatus_to_exitcode(status)
    _CPU[proc.pid] = usage.ru_utime + usage.ru_stime
    for r in readers:
        r.join()
    return chunks.get("out", ""), chunks.get("err", "")


@pytest.fixture(scope="module")
def cluster():
    from ray.cluster_utils import Cluster

    c = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    for _ in range(2):
        c.add_node(num_cpus=1)
    c.wait_for_nodes()
    yield c.address
    c.shutdown()


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """A 60-image synth scene (three buildings, two misfiles) and its local mining: the
    reference, with the CPU seconds it took."""
    root = tmp_path_factory.mktemp("cluster")
    proc = cli("synth", "--scene", "c60", "--seed", 7, "--views", 10, "--buildings", 3,
               "--width", 480, "--mislabel", 2, "--difficulty", 0.3,
               "--out", root / "fresh")  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    shutil.copytree(root / "fresh", root / "local")
    done, cpu = _timed(["mine-pairs", root / "local" / "c60"])
    assert done.returncode == 0, done.stderr
    return {
        "root": root,
        "fresh": root / "fresh" / "c60",
        "local": root / "local" / "c60",
        "cpu": cpu,
    }


def _copy(scene: dict, name: str) -> Path:
    dest = scene["root"] / name
    shutil.rmtree(dest, ignore_errors=True)
    shutil.copytree(scene["fresh"].parent, dest)
    return dest / "c60"


def _same_as_local(scene: dict, got: Path) -> None:
    """The same verified pairs, inliers within RANSAC's tolerance, the same flagged photos."""
    ref = pd.read_parquet(scene["local"] / "pairs.parquet")
    new = pd.read_parquet(got / "pairs.parquet")
    both = ref.merge(new, on=["image_a", "image_b"], suffixes=("_l", "_r"), validate="1:1")
    assert len(both) == len(ref) == len(new)
    assert (both["verified_l"] == both["verified_r"]).all()
    tolerance = (both[["n_inliers_l", "n_inliers_r"]].max(axis=1) * 0.05).clip(lower=3)
    assert ((both["n_inliers_l"] - both["n_inliers_r"]).abs() <= tolerance).all()
    flagged = [
        set(pd.read_parquet(s / "suspicious.parquet").query("flagged")["image_id"])
        for s in (scene["local"], got)
    ]
    assert flagged[0] == flagged[1] and flagged[0]


def test_the_cluster_mines_what_a_local_run_mines_with_a_worker_killed(cluster, scene) -> None:
    target = _copy(scene, "killed-worker")
    args = ["mine-pairs", target, "--executor", "ray", "--address", cluster]
    proc = subprocess.Popen(
        command(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, **ENV},
    )  # fmt: skip
    shards = target / "colmap" / "shards"
    deadline, killed = time.monotonic() + 300, None
    while killed is None and time.monotonic() < deadline and proc.poll() is None:
        for started in shards.glob("*.started") if shards.is_dir() else []:
            try:
                pid = json.loads(started.read_text())["pid"]
            except (OSError, ValueError, KeyError):
                continue
            os.kill(pid, signal.SIGKILL)  # a worker, mid-shard
            killed = started.name
            break
        time.sleep(0.01)
    assert killed, "no shard was seen started"
    _, err = _drain(proc, 600)
    assert proc.returncode == 0, err[-3000:]
    _same_as_local(scene, target)
    # the work ran on the cluster: the driver's own process used a fraction of the CPU
    assert _CPU[proc.pid] <= 0.5 * scene["cpu"], (_CPU[proc.pid], scene["cpu"])
    assert "extract: 4 shards run on the cluster" in err and "match: 4 shards run" in err
    assert not shards.exists(), "merged shards and what the killed worker left are deleted"


def test_a_killed_driver_reruns_only_the_unfinished_shards(cluster, scene) -> None:
    target = _copy(scene, "killed-driver")
    args = ["mine-pairs", target, "--executor", "ray", "--address", cluster]
    proc = subprocess.Popen(
        command(*args),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env={**os.environ, **ENV},
    )
    deadline = time.monotonic() + 300
    while _matched(target) == 0:  # until a first matching shard is merged
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)  # the driver, half-way through matching
    proc.wait()
    again, _ = _timed(args)
    assert again.returncode == 0, again.stderr[-3000:]
    assert "extract: 0 shards run on the cluster" in again.stderr or (
        "extracting 0 images in 0 shards" in again.stderr
    )
    ran = int(again.stderr.split("match: ", 1)[1].split(" shards run", 1)[0])
    assert ran < 4, again.stderr
    _same_as_local(scene, target)


def _matched(scene: Path) -> int:
    """Pairs with a matches row in the scene's database as it is now (0 while it is not
    there, or being replaced by the extraction's merge)."""
    import sqlite3

    try:
        con = sqlite3.connect(
            f"file:{scene / 'colmap' / 'database.db'}?mode=ro", uri=True, timeout=1
        )
        try:
            return int(con.execute("SELECT COUNT(*) FROM matches").fetchone()[0])
        finally:
            con.close()
    except sqlite3.Error:
        return 0


def test_bad_input_is_one_line(cluster, scene) -> None:
    """An unreachable --address (3); a shard's database that is not COLMAP's (2, nothing
    merged into the scene's database)."""
    from doppel_data.colmap.options import ColmapConfig  # noqa: F401 (the shard's settings)
    from doppel_data.stages.mine_pairs import cluster as sharding
    from doppel_data.stages.mine_pairs.config import MineConfig

    target = _copy(scene, "bad")
    refused(
        cli("mine-pairs", target, "--executor", "ray", "--address", "127.0.0.1:9"),
        3,
        "--address 127.0.0.1:9",
    )
    names = sorted(f"images/{p.name}" for p in (target / "images").glob("*.jpg"))
    first = sharding.cut(names, sharding.SHARD_IMAGES)[0]
    key = sharding._key(MineConfig(), "extract", first)
    folder = target / "colmap" / "shards"
    folder.mkdir(parents=True)
    (folder / f"extract-{key}.db").write_bytes(b"not a database")
    (folder / f"extract-{key}.json").write_text(json.dumps({"key": key}))
    refused(
        cli("mine-pairs", target, "--executor", "ray", "--address", cluster),
        2,
        "not a COLMAP database",
    )
    from doppel_data.colmap.database import Database

    assert not Database(target / "colmap" / "database.db").extracted()


def test_a_build_unit_on_the_cluster_shards_its_scene(cluster, scene) -> None:
    """What ``build --executor ray`` does for a scene above SHARD_ABOVE photos: the unit, a
    Ray task itself, runs mine-pairs sharded on the same cluster (nested tasks)."""
    from doppel_data.stages.build import tasks

    target = _copy(scene, "unit")
    row = {"scene": "c60", "category": "synth:7", "split": "train"}

    def unit(threshold: int) -> tuple[dict, int]:
        from doppel_data.stages.mine_pairs import cluster as sharding

        tasks.SHARD_ABOVE = threshold  # in the worker: this scene counts as large
        calls = []
        real = sharding.extract
        sharding.extract = lambda *a, **k: (calls.append(1), real(*a, **k))[1]
        return tasks.run_unit(row, "mine-pairs", {}, target.parent, cluster=True), len(calls)

    ray.init(address=cluster, log_to_driver=False)
    try:
        result, sharded = ray.get(ray.remote(unit).options(num_cpus=1).remote(10))
    finally:
        ray.shutdown()
    assert result["status"] == "ok", result
    assert sharded == 1  # the scene's extraction went out in shards, from inside the unit
    _same_as_local(scene, target)
