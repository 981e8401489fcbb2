"""Retrieval against exhaustive matching on one synthetic scene of 300 images.

    python benchmarks/retrieval.py [--buildings 10] [--views 15] [--k 50]
    python benchmarks/retrieval.py --variants [--seeds 4]

Ten unrelated buildings, two facades each (their friezes match across the facades), so each
image overlaps about 29 others, like a large Commons scene. Features are extracted once;
prints the share of exhaustive's verified pairs that retrieval (VLAD top-k) recovers and its
matching time (VLAD included) as a ratio to exhaustive's, both measured in this run.

With --variants, exhaustive runs once (or --scene names a scene it already mined) and
retrieval is not matched: for several k-means seeds it prints the share of exhaustive's
verified pairs among the candidates of VLAD without and with unit residuals, as float16, with
PCA to 128 dimensions and with PCA-whitening (matching a candidate pair gives the same result
as in the exhaustive run, so this is the recall retrieval would reach).
"""

from __future__ import annotations

import argparse
import shutil
import sqlite3
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from doppel_data import registry
from doppel_data.stages.mine_pairs import retrieval
from doppel_data.stages.mine_pairs import runner as mine
from doppel_data.stages.sources import synth


def clear_matches(db: Path) -> None:
    con = sqlite3.connect(db)
    con.execute("DELETE FROM matches")
    con.execute("DELETE FROM two_view_geometries")
    con.commit()
    con.close()


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--buildings", type=int, default=10)
    parser.add_argument("--views", type=int, default=15)
    parser.add_argument("--k", type=int, default=50)
    parser.add_argument("--features", type=int, default=2048)
    parser.add_argument("--variants", action="store_true")
    parser.add_argument("--seeds", type=int, default=4)
    parser.add_argument("--scene", type=Path, help="with --variants: a scene mined exhaustively")
    args = parser.parse_args()
    if args.variants and args.scene:
        variants(args.scene, pd.read_parquet(args.scene / "pairs.parquet"), args)
        return
    with tempfile.TemporaryDirectory() as tmp:
        cfg = synth.SynthConfig(
            scene="big", seed=11, views=args.views, buildings=args.buildings, difficulty=0.0
        )  # the figures of docs/benchmarks.md
        scene = registry.call("synth", cfg, Path(tmp))
        n = len(pd.read_parquet(scene / "images.parquet"))
        exhaustive_cfg = mine.MineConfig(max_num_features=args.features, exhaustive_max=n)
        t = time.perf_counter()
        registry.call("mine-pairs", exhaustive_cfg, scene)
        total = time.perf_counter() - t
        exhaustive = pd.read_parquet(scene / "pairs.parquet")
        if args.variants:
            variants(scene, exhaustive, args)
            return
        # the same features, matched again from scratch: exhaustive's matching time alone
        clear_matches(scene / "colmap" / "database.db")
        t = time.perf_counter()
        registry.call("mine-pairs", exhaustive_cfg, scene)
        t_exhaustive = time.perf_counter() - t
        clear_matches(scene / "colmap" / "database.db")
        retrieval_cfg = mine.MineConfig(max_num_features=args.features, exhaustive_max=10, k=args.k)
        t = time.perf_counter()
        registry.call("mine-pairs", retrieval_cfg, scene)
        t_retrieval = time.perf_counter() - t
        retrieved = pd.read_parquet(scene / "pairs.parquet")
        shutil.rmtree(scene)
    key = ["image_a", "image_b"]
    want = exhaustive.loc[exhaustive["verified"], key]
    got = retrieved.loc[retrieved["verified"], key]
    recovered = len(want.merge(got, on=key))
    print(f"{n} images, {n * (n - 1) // 2:,} pairs; first exhaustive run {total:.0f} s")
    print(f"exhaustive: {len(want):,} verified pairs, matching {t_exhaustive:.1f} s")
    share, ratio = recovered / len(want), t_retrieval / t_exhaustive
    print(f"retrieval k={args.k}: {len(retrieved):,} pairs with matches, {len(got):,} verified")
    print(f"recovers {recovered:,}/{len(want):,} = {share:.3f} of exhaustive's verified pairs")
    print(f"matching {t_retrieval:.1f} s = {ratio:.2f} of exhaustive's time")
    strong = exhaustive.loc[exhaustive["n_inliers"] >= 20, key]
    share = len(strong.merge(got, on=key)) / len(strong)
    print(f"of exhaustive's pairs with >= 20 inliers: {share:.3f} recovered ({len(strong):,})")


def variants(scene: Path, exhaustive: pd.DataFrame, args: argparse.Namespace) -> None:
    import numpy as np

    from doppel_data.colmap.database import Database

    images = pd.read_parquet(scene / "images.parquet")
    names = sorted(images["local_path"])
    row = {n: i for i, n in enumerate(names)}
    path = dict(zip(images["image_id"], images["local_path"], strict=True))
    v = exhaustive[exhaustive["verified"]]
    want = {
        tuple(sorted((row[path[a]], row[path[b]])))
        for a, b in zip(v["image_a"], v["image_b"], strict=True)
    }
    db = Database(scene / "colmap" / "database.db")
    for seed in range(args.seeds):
        rng = np.random.default_rng(seed)
        centres = retrieval.visual_words(db, names, rng)
        plain = np.stack(
            [retrieval.vlad(d, centres, unit_residuals=False) for d in db.iter_descriptors(names)]
        )
        full = np.stack([retrieval.vlad(d, centres) for d in db.iter_descriptors(names)])
        shares = []
        for label, x, dims, whiten in (
            ("residuals not normalised", plain, 0, False),
            ("float16", full, 0, False),
            ("PCA 128", full, 128, False),
            ("PCA-whitened 128", full, 128, True),
        ):
            x = x.astype(np.float16).astype(np.float32)
            if dims:
                centred = x - x.mean(axis=0)
                _, sv, vt = np.linalg.svd(centred, full_matrices=False)
                x = centred @ vt[:dims].T / (sv[:dims] if whiten else 1)
                x /= np.linalg.norm(x, axis=1, keepdims=True)
            got = {tuple(p) for p in retrieval.top_k(x, args.k).tolist()}
            shares.append(f"{label} {len(want & got) / len(want):.3f}")
        print(f"seed {seed}: " + ", ".join(shares))


if __name__ == "__main__":
    main()
