"""KNN mislabel filter on a generated graph: seconds and peak memory.

python benchmarks/knn_filter.py [--images 10000] [--pairs 1000000]
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from doppel_data.mine import knn
from doppel_data.mine.config import FilterConfig


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--images", type=int, default=10_000)
    parser.add_argument("--pairs", type=int, default=1_000_000)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    n = args.images
    truth = np.array(["north", "south"])[rng.integers(0, 2, n)]
    a, b = rng.integers(0, n, args.pairs), rng.integers(0, n, args.pairs)
    same = truth[a] == truth[b]
    inliers = np.where(same, rng.integers(50, 300, a.size), rng.integers(15, 40, a.size))
    ids = np.array([f"i{x}" for x in range(n)])
    pairs = pd.DataFrame({"image_a": ids[a], "image_b": ids[b], "n_inliers": inliers,
                          "verified": True})  # fmt: skip
    labels = truth.copy()
    planted = rng.choice(n, n // 100, replace=False)
    labels[planted] = np.where(labels[planted] == "north", "south", "north")
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t = time.perf_counter()
    votes = knn.knn_votes(list(ids), list(labels), pairs, FilterConfig())
    seconds = time.perf_counter() - t
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    found = set(np.flatnonzero(votes["flagged"]))
    print(f"{n:,} images, {args.pairs:,} pairs: {seconds:.1f} s, peak RSS {peak / 1024:.0f} MiB "
          f"({(peak - before) / 1024:.0f} MiB over the input); planted {len(planted)}, "
          f"flagged {len(found)}, of them planted {len(found & set(planted))}")  # fmt: skip


if __name__ == "__main__":
    main()
