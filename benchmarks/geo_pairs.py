"""``geo-pairs`` at a city's size, on generated poses: the whole command, seconds and peak RSS.

    python benchmarks/geo_pairs.py [--images 100000]

A scene folder whose ``images.parquet`` holds ``--images`` posed photos as a Mapillary
collection has them: a 3 km x 3 km grid of streets 100 m apart, driven in both directions, a
frame every 2 m or so along each lane, each looking along the street within 10 degrees (one in
ten looking sideways, at the facades), in sequences of 100 frames one second apart. Then
``doppel-data geo-pairs SCENE --dry-run``: reading the poses, the k-d tree search, the rule on
every pair within reach (the view cones measured for each close pair), the sequence gaps, the
counts. Matching is left out (--dry-run), so no picture is needed.
"""

from __future__ import annotations

import argparse
import gc
import math
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

LAT, LON, EARTH = 48.85, 2.35, 6_371_008.8


def make_scene(folder: Path, n: int, rng: np.random.Generator) -> None:
    streets = np.arange(0, 3001, 100.0)
    along = rng.uniform(0, 3000, n)  # where on its street
    street = rng.choice(streets, n)
    east_west = rng.random(n) < 0.5
    forward = rng.random(n) < 0.5  # which way it is driven
    lane = np.where(forward, 2.0, -2.0)
    x = np.where(east_west, along, street + lane)
    y = np.where(east_west, street + lane, along)
    heading = np.where(east_west, np.where(forward, 90.0, 270.0), np.where(forward, 0.0, 180.0))
    sideways = rng.random(n) < 0.1
    heading = heading + np.where(sideways, rng.choice([-90.0, 90.0], n), 0.0)
    heading = (heading + rng.uniform(-10, 10, n)) % 360
    order = np.lexsort((along, forward, street, east_west))
    sequence = np.empty(n, object)
    sequence[order] = [f"seq{k // 100}" for k in range(n)]
    captured = np.empty(n)
    captured[order] = 1.7e9 + np.arange(n, dtype=float)
    lat = LAT + np.degrees((y - 1500) / EARTH)
    lon = LON + np.degrees((x - 1500) / (EARTH * math.cos(math.radians(LAT))))
    table = pa.table(
        {
            "scene": ["city"] * n,
            "image_id": [f"mapillary:{k}" for k in range(n)],
            "local_path": [f"images/{k}.jpg" for k in range(n)],
            "sha1": [f"{k:040x}" for k in range(n)],
            "direction": pa.nulls(n, pa.string()),
            "status": ["ok"] * n,
            "camera_lat": lat,
            "camera_lon": lon,
            "camera_heading": heading,
            "camera_fov": np.full(n, 60.0),
            "captured_at": captured,
            "sequence": sequence.tolist(),
        }
    )
    folder.mkdir(parents=True)
    pq.write_table(table, folder / "images.parquet")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--images", type=int, default=100_000)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        scene = Path(tmp) / "city"
        make_scene(scene, args.images, np.random.default_rng(0))
        gc.collect()  # RUSAGE_CHILDREN counts what a forked child shares of this process
        t = time.perf_counter()
        proc = subprocess.run(
            [sys.executable, "-m", "doppel_data.cli", "geo-pairs", str(scene), "--dry-run"],
            capture_output=True,
            text=True,
        )
        seconds = time.perf_counter() - t
        if proc.returncode != 0:
            sys.exit(proc.stderr[-3000:])
        peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1e6
        found = [ln.strip() for ln in proc.stderr.splitlines() if "candidate pairs" in ln]
        print(f"geo-pairs --dry-run on {args.images:,} posed photos: {seconds:.1f} s, "
              f"peak RSS {peak:.2f} GB; {found[-1] if found else ''}")  # fmt: skip


if __name__ == "__main__":
    main()
