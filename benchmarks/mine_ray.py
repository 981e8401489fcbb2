"""mine-pairs on this machine against ``mine-pairs --executor ray`` on a local Ray cluster of
the same cores: the scheduling overhead of the shards, measured in one run.

    python benchmarks/mine_ray.py [--views 10] [--buildings 3] [--width 640] [--runs 3]
    python benchmarks/mine_ray.py --resume [...]

One synth scene (``--views`` photos a side, ``--buildings`` buildings of two sides); each run
mines a fresh copy of it locally and a fresh copy on the cluster (started once, before the
runs, with as many CPUs as this machine has: its start is not counted), alternating, as
whole commands. Prints each pair's wall seconds and ratio (cluster over local), the median
ratio, and the cluster run's CPU seconds of the driver process alone. With ``--resume``: a
clean cluster run against the rerun of a run SIGKILLed once half of the candidate pairs were
matched and merged (the rerun's time over the clean run's).
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CLI = [sys.executable, "-m", "doppel_data.cli"]


def timed(args: list[str]) -> tuple[float, float]:
    """Wall and CPU seconds (of the process itself and its own children) of a command."""
    t = time.perf_counter()
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t
    if status != 0:
        raise SystemExit(f"{' '.join(args)} failed: {proc.stderr.read().decode()[-2000:]}")
    return wall, usage.ru_utime + usage.ru_stime


def resume(root: Path, address: str, run: int) -> float:
    """A clean cluster run's wall seconds against the rerun of a run killed once half of
    the candidate pairs were matched and merged (the rerun's seconds over the clean run's)."""
    import sqlite3

    def command(scene: Path) -> list[str]:
        return [*CLI, "mine-pairs", str(scene), "--executor", "ray", "--address", address]

    clean, killed = root / f"clean-{run}", root / f"killed-{run}"
    for folder in (clean, killed):
        shutil.copytree(root / "fresh", folder)
    whole, _ = timed(command(clean / "s"))
    (total,) = (
        sqlite3.connect(clean / "s" / "colmap" / "database.db")
        .execute("SELECT COUNT(*) FROM matches")
        .fetchone()
    )
    proc = subprocess.Popen(
        command(killed / "s"), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    db = killed / "s" / "colmap" / "database.db"
    merged = 0
    while proc.poll() is None and merged < total / 2:
        time.sleep(0.02)
        try:
            (merged,) = (
                sqlite3.connect(db, timeout=1).execute("SELECT COUNT(*) FROM matches").fetchone()
            )
        except sqlite3.Error:
            merged = 0
    proc.kill()
    proc.wait()
    again, _ = timed(command(killed / "s"))
    for folder in (clean, killed):
        shutil.rmtree(folder)
    print(f"run {run}: clean {whole:.1f} s, rerun after a kill with {merged:,} of {total:,} "
          f"pairs merged {again:.1f} s, ratio {again / whole:.3f}", flush=True)  # fmt: skip
    return again / whole


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--views", type=int, default=10)
    parser.add_argument("--buildings", type=int, default=3)
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument(
        "--resume",
        action="store_true",
        help="instead: a clean cluster run against a run SIGKILLed half-way through matching "
        "plus its rerun (the rerun's time over the clean run's)",
    )
    args = parser.parse_args()
    from ray.cluster_utils import Cluster

    cores = os.cpu_count() or 1
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        scene_args = ["--views", str(args.views), "--buildings", str(args.buildings)]
        subprocess.run(
            [*CLI, "synth", "--scene", "s", "--seed", "7", *scene_args,
             "--width", str(args.width), "--out", str(root / "fresh")],
            check=True, capture_output=True,
        )  # fmt: skip
        cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": cores})
        cluster.wait_for_nodes()
        rows = []
        try:
            if args.resume:
                rows = [resume(root, cluster.address, run) for run in range(args.runs)]
                print(f"median rerun over clean: {statistics.median(rows):.3f}")
                return
            for run in range(args.runs):
                got = {}
                for mode in ("local", "ray"):
                    copy = root / f"{mode}-{run}"
                    shutil.copytree(root / "fresh", copy)
                    extra = ["--executor", "ray", "--address", cluster.address]
                    cmd = [*CLI, "mine-pairs", str(copy / "s"), *(extra if mode == "ray" else [])]
                    got[mode] = timed(cmd)
                    shutil.rmtree(copy)
                ratio = got["ray"][0] / got["local"][0]
                rows.append(ratio)
                print(
                    f"run {run}: local {got['local'][0]:.1f} s, cluster {got['ray'][0]:.1f} s "
                    f"(driver CPU {got['ray'][1]:.1f} s of the local run's {got['local'][1]:.1f}"
                    f" s), ratio {ratio:.3f}",
                    flush=True,
                )
        finally:
            cluster.shutdown()
    n = args.views * 2 * args.buildings
    print(
        f"{n} images, {n * (n - 1) // 2:,} pairs, {cores} cores: median ratio "
        f"{statistics.median(rows):.3f} (min {min(rows):.3f}, max {max(rows):.3f})"
    )


if __name__ == "__main__":
    main()
