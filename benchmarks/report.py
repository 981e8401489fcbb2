"""report on a generated manifest of 1,000,000 pairs over 222 scenes (goal: under a minute).

    python benchmarks/report.py [--pairs 1000000]

There are no image files: sheets show placeholders, so the figure covers the tables,
baselines, plots and page, not image decoding (sheets draw a handful of pairs anyway). The
report runs as `doppel-data report` in a child process: its peak RSS is its own.
"""

from __future__ import annotations

import argparse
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


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--pairs", type=int, default=1_000_000)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    n = args.pairs
    with tempfile.TemporaryDirectory() as tmp:
        manifest = Path(tmp) / "manifest"
        label = rng.integers(0, 2, n)
        df = pd.DataFrame(
            {
                "pair_id": [f"{k:016x}" for k in range(n)],
                "split": "train",
                "set": "train",
                "scene": np.array([f"scene_{k:03d}" for k in range(222)])[rng.integers(0, 222, n)],
                "image_a": rng.integers(0, 76_000, n).astype(str),
                "image_b": rng.integers(0, 76_000, n).astype(str),
                "path_a": "scenes/x/images/a.jpg",
                "path_b": "scenes/x/images/b.jpg",
                "sha1_a": "0" * 40,
                "sha1_b": "1" * 40,
                "label": label.astype(np.int8),
                "n_raw_matches": rng.integers(1, 800, n),
                "n_inliers": rng.integers(0, 400, n) + 100 * label,
                "n_kp_a": rng.integers(500, 8192, n),
                "n_kp_b": rng.integers(500, 8192, n),
                "source": "natural",
                "flipped": None,
            }
        )
        for s in ("train", "train_flip", "train_megadepth", "test"):
            part = df if s == "train" else df.iloc[:0]
            write_table(
                pa.Table.from_pandas(part, schema=schemas.MANIFEST, preserve_index=False),
                manifest / f"{s}.parquet",
            )
        registry.complete("split", None, manifest, settings="benchmark", inputs={})  # as split
        del df
        cmd = [
            sys.executable,
            "-m",
            "doppel_data.cli",
            "report",
            str(manifest),
            "--out",
            str(Path(tmp) / "report"),
        ]
        t = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        seconds = time.perf_counter() - t
        peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    print(f"report of {n:,} pairs over 222 scenes: {seconds:.1f} s, peak RSS {peak:,.0f} MiB")


if __name__ == "__main__":
    main()
