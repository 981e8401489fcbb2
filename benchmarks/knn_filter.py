"""KNN mislabel filter on a generated graph: seconds and peak memory.

python benchmarks/knn_filter.py [--images 10000] [--pairs 1000000] [--reference]

Pairs join random images (no locality: each image shares a matched neighbour with about
N * (1 - exp(-d^2 / N)) others, the worst case for the sparse product). With --reference the
verdicts are compared with brute-force cosine neighbours over the dense rows (scikit-learn,
the filter's method before the sparse product): quadratic, so keep --images small.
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
    parser.add_argument("--reference", action="store_true")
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
    if args.reference:
        t = time.perf_counter()
        old = reference_flags(ids, labels, pairs, FilterConfig())
        same = (old == votes["flagged"].to_numpy()).all()
        print(f"brute-force cosine: {time.perf_counter() - t:.1f} s; same verdicts: {same} "
              f"({int(old.sum())} flagged)")  # fmt: skip


def reference_flags(ids: np.ndarray, labels: np.ndarray, pairs: pd.DataFrame,
                    config: FilterConfig) -> np.ndarray:  # fmt: skip
    """The verdicts by exhaustive cosine neighbours of the adjacency rows."""
    import scipy.sparse as sp
    from sklearn.neighbors import NearestNeighbors

    n = len(ids)
    pos = {x: i for i, x in enumerate(ids)}
    a, b = pairs["image_a"].map(pos).to_numpy(), pairs["image_b"].map(pos).to_numpy()
    w = pairs["n_inliers"].to_numpy(float)
    adj = sp.coo_matrix((np.r_[w, w], (np.r_[a, b], np.r_[b, a])), shape=(n, n)).tocsr()
    nn = NearestNeighbors(n_neighbors=config.knn_k + 1, metric="cosine", algorithm="brute")
    dist, idx = nn.fit(adj).kneighbors(adj)
    valid = (idx != np.arange(n)[:, None]) & (dist < 1 - 1e-9)
    keep = valid & (np.cumsum(valid, axis=1) <= config.knn_k)
    votes = keep.sum(axis=1)
    agree = (keep & (labels[idx] == labels[:, None])).sum(axis=1) / np.maximum(votes, 1)
    return (votes >= config.min_neighbours) & (agree < config.min_agreement)


if __name__ == "__main__":
    main()
