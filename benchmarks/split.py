"""split on generated input: 1,000,000 candidate pairs over 222 scenes (16 of them test).

    python benchmarks/split.py [--pairs 1000000] [--scenes 222] [--flips] [--profile]

Scene folders get pairs.parquet, flip/pairs.parquet and images.parquet, and the dHash cache is
filled beforehand (there are no image files), so the figure is the split's own work: reading,
sampling, leakage checks and writing. Prints seconds and peak RSS.
"""

from __future__ import annotations

import argparse
import hashlib
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from doppel_data import registry
from doppel_data.scene import schemas
from doppel_data.scene.files import write_table
from doppel_data.scene.folder import FLIP_SUFFIX, Scene
from doppel_data.stages.flip.config import FlipConfig
from doppel_data.stages.mine_pairs.config import MineConfig
from doppel_data.stages.split import runner as split


def make_scene(
    root: Path, name: str, n_pairs: int, rng: np.random.Generator, flips: bool
) -> list[str]:
    n_img = max(10, int(np.sqrt(n_pairs * 4)))
    ids = np.array([f"{name}:{k}" for k in range(n_img)], dtype=object)
    sha1 = np.array([hashlib.sha1(f"{name}:{k}".encode()).hexdigest() for k in range(n_img)])
    dirs = rng.choice(["north", "south"], n_img)
    a = rng.integers(0, n_img, n_pairs)
    b = (a + rng.integers(1, n_img, n_pairs)) % n_img
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    pairs = pd.DataFrame(
        {
            "scene": name,
            "image_a": ids[lo],
            "image_b": ids[hi],
            "n_kp_a": 4000,
            "n_kp_b": 4000,
            "n_raw_matches": rng.integers(1, 500, n_pairs),
            "n_inliers": rng.integers(0, 400, n_pairs),
            "config": "UNCALIBRATED",
            "direction_a": dirs[lo],
            "direction_b": dirs[hi],
        }
    ).drop_duplicates(["image_a", "image_b"])
    pairs["verified"] = pairs["n_inliers"] >= 15
    pairs["label"] = (pairs["direction_a"] == pairs["direction_b"]).astype("Int8")
    scene = root / name
    # the KNN filter's verdicts: about 1% of the images flagged (their pairs are left out)
    flagged = rng.random(n_img) < 0.01
    suspicious = pd.DataFrame(
        {
            "image_id": ids,
            "direction": dirs,
            "neighbour_directions": [[]] * n_img,
            "neighbours": [[]] * n_img,
            "agreement": np.nan,
            "flagged": flagged,
            "kept_by_geometry": False,
        }
    )
    write_table(
        pa.Table.from_pandas(suspicious, schema=schemas.SUSPICIOUS, preserve_index=False),
        scene / "suspicious.parquet",
    )
    write_table(
        pa.Table.from_pandas(
            pairs[schemas.PAIRS.names], schema=schemas.PAIRS, preserve_index=False
        ),
        scene / "pairs.parquet",
    )
    images = pd.DataFrame({k: None for k in schemas.IMAGES.names}, index=range(n_img))
    images["image_id"], images["sha1"], images["status"] = ids, sha1, "ok"
    images["local_path"] = [f"images/{s}.jpg" for s in sha1]
    images["license"], images["artist"] = "CC BY-SA 4.0", "A. Photographer"  # the rule keeps
    write_table(
        pa.Table.from_pandas(images, schema=schemas.IMAGES, preserve_index=False),
        scene / "images.parquet",
    )
    registry.complete("mine-pairs", MineConfig(), Scene(scene))  # as if mined here
    if flips:
        write_flips(Scene(scene), pairs, images, rng)
    return list(sha1)


def write_flips(
    scene: Scene, pairs: pd.DataFrame, images: pd.DataFrame, rng: np.random.Generator
) -> None:
    """As flip writes them: a mirror of image_b for a sample of the positives."""
    pos = pairs[pairs["label"] == 1]
    flips = pos.sample(min(len(pos), 2000), random_state=int(rng.integers(2**31))).copy()
    flips["image_b"] = flips["image_b"] + FLIP_SUFFIX
    flips["label"], flips["source"], flips["flipped"] = 0, "flip", "b"
    flips["label"] = flips["label"].astype("Int8")
    mirrored = images.copy()
    mirrored["image_id"] = mirrored["image_id"] + FLIP_SUFFIX
    mirrored["local_path"] = "flip/" + mirrored["local_path"]
    write_table(
        pa.Table.from_pandas(mirrored, schema=schemas.IMAGES, preserve_index=False),
        scene.flip_images,
    )
    write_table(
        pa.Table.from_pandas(
            flips[schemas.FLIP_PAIRS.names], schema=schemas.FLIP_PAIRS, preserve_index=False
        ),
        scene.flip_pairs,
    )
    registry.complete("flip", FlipConfig(), scene)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--pairs", type=int, default=1_000_000)
    parser.add_argument("--scenes", type=int, default=222)
    parser.add_argument("--profile", action="store_true", help="then profile one more run")
    parser.add_argument(
        "--flips", action="store_true", help="training scenes get mirrored pairs too (flip's files)"
    )
    parser.add_argument("--keep", type=Path, help="write the input here and keep it (no run)")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as tmp:
        if args.keep:
            tmp = str(args.keep)
        root = Path(tmp) / "scenes"
        names = [f"scene_{k:03d}" for k in range(args.scenes)]
        sha1s = []
        for k, name in enumerate(names):
            sha1s += make_scene(
                root, name, args.pairs // args.scenes, rng, flips=args.flips and k >= 16
            )
        hashes = rng.integers(0, 2**63, len(sha1s), dtype=np.int64).astype(np.uint64)
        write_table(pa.table({"sha1": sha1s, "dhash": hashes}), root / "phash.parquet")
        lm = Path(tmp) / "landmarks.csv"
        lm.write_text(
            "scene,category,split\n"
            + "".join(f"{n},x,{'test' if k < 16 else 'train'}\n" for k, n in enumerate(names))
        )
        out = Path(tmp) / "manifest"
        if args.keep:
            print(
                f"input in {tmp}; split it with: doppel-data split --scenes {root} "
                f"--landmarks {lm} --phash-threshold 2 --out {out}"
            )
            return
        cmd = [
            sys.executable,
            "-m",
            "doppel_data.cli",
            "split",
            "--scenes",
            str(root),
            "--landmarks",
            str(lm),
            "--phash-threshold",
            "2",
            "--out",
            str(out),
        ]
        t = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        seconds = time.perf_counter() - t
        peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
        sizes = {s: len(pd.read_parquet(out / f"{s}.parquet")) for s in split.SETS}
        if args.profile:
            import pstats

            prof = Path(tmp) / "split.prof"
            subprocess.run(
                [sys.executable, "-m", "cProfile", "-o", str(prof), *cmd[1:-1], str(out) + "2"],
                check=True,
                stdout=subprocess.DEVNULL,
            )
            pstats.Stats(str(prof)).sort_stats("cumulative").print_stats(40)
            pstats.Stats(str(prof)).sort_stats("tottime").print_stats(25)
    print(
        f"{args.pairs:,} candidate pairs over {args.scenes} scenes: split in {seconds:.1f} s "
        f"(the CLI, in a child process), peak RSS {peak:,.0f} MiB; rows {sizes}"
    )


if __name__ == "__main__":
    main()
