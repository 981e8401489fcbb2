"""KNN mislabel filter on a generated graph: seconds and peak memory.

python benchmarks/knn_filter.py [--images 10000] [--pairs 1000000] [--reference]
python benchmarks/knn_filter.py --command [--images 100000] [--pairs 10000000] [--counts]

Pairs join random images (no locality: each image shares a matched neighbour with about
N * (1 - exp(-d^2 / N)) others, the worst case for the sparse product). With --reference the
verdicts are compared with brute-force cosine neighbours over the dense rows (scikit-learn,
the filter's method before the sparse product): quadratic, so keep --images small.

With --command it times the whole ``doppel-data filter SCENE`` as its own process (start-up,
reading, the product, the suspicious, writing) on a scene folder holding only images.parquet and
pairs.parquet: two facades, 85% of pairs within a facade, 200 planted mislabels; a photo
matches photos taken near it along its facade (--random: anywhere on it). Prints the
seconds and peak RSS of the command and of each part (from a profile of one more run).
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

from doppel_data.stages.mine_pairs import knn
from doppel_data.stages.mine_pairs.config import FilterConfig


def scene_folder(
    root: Path, n: int, n_pairs: int, local: bool = True, evidence: bool = True
) -> tuple[Path, set[str]]:
    """images.parquet and pairs.parquet of a two-facade scene; the planted image ids.
    ``local``: a photo matches photos taken near it; otherwise any photo of the facade (at
    100,000 photos the neighbours then share almost no partner and the votes are noise).
    ``evidence``: the pairs carry mine-pairs' evidence columns (the evidence rule judges;
    same-facade pairs cover more and conflict less, with overlapping spreads), else counts
    only (the margin rule judges, after one warning line)."""
    from doppel_data.scene import schemas
    from doppel_data.scene.files import write_frame

    rng = np.random.default_rng(0)
    truth = np.where(np.arange(n) < n // 2, "north", "south")
    ids = np.array([f"commons:{i}" for i in range(n)], dtype=object)
    labels = truth.copy()
    planted = rng.choice(n, 200, replace=False)
    labels[planted] = np.where(labels[planted] == "north", "south", "north")
    # photos along each facade in order: a photo matches those taken near it (a step of
    # about 1% of the facade), on its own facade 85% of the time, else the other one's
    a = rng.integers(0, n, n_pairs)
    within = rng.random(n_pairs) < 0.85
    half = n // 2
    if local:
        step = np.rint(rng.normal(0, max(half // 100, 2), n_pairs)).astype(np.int64)
    else:
        step = rng.integers(0, half, n_pairs)
    start = np.where(within, a // half, 1 - a // half) * half
    b = start + (a % half + step) % half
    keep = a != b
    a, b = a[keep], b[keep]
    same = truth[a] == truth[b]
    inliers = np.where(same, rng.integers(50, 300, a.size), rng.integers(15, 40, a.size))
    scene = root / "big"
    scene.mkdir(parents=True)
    images = pd.DataFrame({name: None for name in schemas.IMAGES.names}, index=range(n))
    local = [f"images/{i}.jpg" for i in range(n)]
    images = images.assign(
        scene="big",
        image_id=ids,
        local_path=local,
        direction=labels,
        status="ok",
        categories=[[] for _ in range(n)],
    )
    write_frame(images, schemas.IMAGES, scene / "images.parquet")
    la, lb = labels[a], labels[b]
    pairs = pd.DataFrame(
        {
            "scene": "big",
            "image_a": ids[a],
            "image_b": ids[b],
            "n_kp_a": 4000,
            "n_kp_b": 4000,
            "n_raw_matches": inliers + 10,
            "n_inliers": inliers,
            "config": "UNCALIBRATED",
            "verified": True,
            "direction_a": la,
            "direction_b": lb,
            "label": (la == lb).astype("int8"),
        }
    )
    schema = schemas.PAIRS
    if evidence:
        schema = schemas.PAIRS_MINED
        pairs["coverage"] = np.clip(np.where(same, 0.6, 0.45) + rng.normal(0, 0.15, a.size), 0, 1)
        pairs["conflict"] = np.clip(np.where(same, 0.2, 0.35) + rng.normal(0, 0.15, a.size), 0, 1)
        pairs["overlap"] = np.clip(rng.normal(0.7, 0.1, a.size), 0, 1)
    write_frame(pairs, schema, scene / "pairs.parquet")
    return scene, {str(ids[i]) for i in planted}


def command(args: argparse.Namespace) -> None:
    import os
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory(dir=Path(__file__).parent) as tmp:
        t = time.perf_counter()
        scene, planted = scene_folder(
            Path(tmp), args.images, args.pairs, not args.random, not args.counts
        )
        print(
            f"made {args.images:,} images, {args.pairs:,} pairs in {time.perf_counter() - t:.0f} s",
            flush=True,
        )
        cmd = [sys.executable, "-m", "doppel_data.cli", "filter", str(scene)]
        t = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        _, status, usage = os.wait4(proc.pid, 0)
        seconds = time.perf_counter() - t
        assert status == 0, "filter failed"
        suspicious = pd.read_parquet(scene / "suspicious.parquet")
        flagged = set(suspicious.loc[suspicious["flagged"], "image_id"])
        print(
            f"doppel-data filter (whole command): {seconds:.1f} s, peak RSS "
            f"{usage.ru_maxrss / 1024:.0f} MiB; planted {len(planted)}, flagged {len(flagged)},"
            f" of them planted {len(flagged & planted)}",
            flush=True,
        )
        if args.profile:
            prof = Path(tmp) / "filter.prof"
            subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "cProfile",
                    "-o",
                    str(prof),
                    "-m",
                    "doppel_data.cli",
                    "filter",
                    str(scene),
                ],
                check=True,
                capture_output=True,
            )
            import pstats

            pstats.Stats(str(prof)).sort_stats("cumulative").print_stats(25)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--images", type=int, default=None)
    parser.add_argument("--pairs", type=int, default=None)
    parser.add_argument("--reference", action="store_true")
    parser.add_argument("--command", action="store_true")
    parser.add_argument("--profile", action="store_true", help="--command: profile one more run")
    parser.add_argument(
        "--random", action="store_true", help="--command: partners anywhere on the facade"
    )
    parser.add_argument(
        "--counts",
        action="store_true",
        help="--command: pairs without the evidence columns (the margin rule judges)",
    )
    args = parser.parse_args()
    if args.command:
        args.images, args.pairs = args.images or 100_000, args.pairs or 10_000_000
        command(args)
        return
    args.images, args.pairs = args.images or 10_000, args.pairs or 1_000_000
    rng = np.random.default_rng(0)
    n = args.images
    truth = np.array(["north", "south"])[rng.integers(0, 2, n)]
    a, b = rng.integers(0, n, args.pairs), rng.integers(0, n, args.pairs)
    same = truth[a] == truth[b]
    inliers = np.where(same, rng.integers(50, 300, a.size), rng.integers(15, 40, a.size))
    ids = np.array([f"i{x}" for x in range(n)])
    pairs = pd.DataFrame(
        {"image_a": ids[a], "image_b": ids[b], "n_inliers": inliers, "verified": True}
    )
    labels = truth.copy()
    planted = rng.choice(n, n // 100, replace=False)
    labels[planted] = np.where(labels[planted] == "north", "south", "north")
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t = time.perf_counter()
    suspicious = knn.judge(list(ids), list(labels), pairs, FilterConfig())
    seconds = time.perf_counter() - t
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    found = set(np.flatnonzero(suspicious["flagged"]))
    print(
        f"{n:,} images, {args.pairs:,} pairs: {seconds:.1f} s, peak RSS {peak / 1024:.0f} MiB "
        f"({(peak - before) / 1024:.0f} MiB over the input); planted {len(planted)}, "
        f"flagged {len(found)}, of them planted {len(found & set(planted))}"
    )
    if args.reference:
        t = time.perf_counter()
        old = reference_flags(ids, labels, pairs, FilterConfig())
        same = (old == suspicious["flagged"].to_numpy()).all()
        print(
            f"brute-force cosine: {time.perf_counter() - t:.1f} s; same verdicts: {same} "
            f"({int(old.sum())} flagged)"
        )


def reference_flags(
    ids: np.ndarray, labels: np.ndarray, pairs: pd.DataFrame, config: FilterConfig
) -> np.ndarray:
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
    suspicious = keep.sum(axis=1)
    agree = (keep & (labels[idx] == labels[:, None])).sum(axis=1) / np.maximum(suspicious, 1)
    return (suspicious >= config.min_neighbours) & (agree < config.min_agreement)


if __name__ == "__main__":
    main()
