"""How hard a synth test set is: the #matches and %matches baselines' AP per difficulty.

Renders ``--scenes`` synth scenes at each ``--difficulty``, mines them (COLMAP on the CPU),
keeps what split keeps for a test scene (verified, labelled, not flagged, balanced) and prints
the mean AP over scenes of both baselines, as the report computes it. The paper's real test
set gives #matches AP 83.4 and %matches AP 81.2; synth's default difficulty is chosen to land
between 75 and 90 (docs/benchmarks.md).

    python benchmarks/synth_difficulty.py --scenes 6 --difficulty 0 0.5 1
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from doppel_data import registry
from doppel_data.sampling import scene_rng
from doppel_data.scene.folder import Scene
from doppel_data.stages.mine_pairs import runner as mine
from doppel_data.stages.report.metrics import baseline
from doppel_data.stages.sources import synth
from doppel_data.stages.split import rows


def test_pairs(scene: Scene) -> pd.DataFrame:
    pairs, _ = rows.candidates(
        scene, scene.pairs, unverified=False, flagged=scene.flagged(), refused=set()
    )
    return rows.balanced(
        pairs, None, scene_rng(0, scene.name), strict=True, presorted=True
    ).to_pandas()


def measure(difficulty: float, n_scenes: int, views: int, root: Path) -> dict:
    frames, t = [], time.perf_counter()
    for seed in range(n_scenes):
        config = synth.SynthConfig(
            scene=f"d{difficulty:g}_{seed}", seed=100 + seed, views=views, difficulty=difficulty
        )
        scene = Scene(registry.call("synth", config, root))
        registry.call("mine-pairs", mine.MineConfig(max_num_features=2048), scene)
        frames.append(test_pairs(scene))
    df = pd.concat(frames, ignore_index=True)
    b = baseline(df)
    neg, pos = df[df["label"] == 0]["n_inliers"], df[df["label"] == 1]["n_inliers"]
    return {
        "difficulty": difficulty,
        "pairs": len(df),
        "ap_matches": b["matches"]["ap_mean"],
        "ap_ratio": b["ratio"]["ap_mean"],
        "scored": b["matches"]["scenes_scored"],
        "neg_median": float(np.median(neg)) if len(neg) else None,
        "pos_median": float(np.median(pos)) if len(pos) else None,
        "seconds": round(time.perf_counter() - t, 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=6)
    parser.add_argument("--views", type=int, default=6)
    parser.add_argument("--difficulty", type=float, nargs="+", default=[0.0, 0.5, 1.0])
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for d in args.difficulty:
            r = measure(d, args.scenes, args.views, Path(tmp))
            print(
                f"difficulty {r['difficulty']:.2f}: #matches AP {r['ap_matches']}, %matches "
                f"AP {r['ap_ratio']} over {r['scored']} scenes, {r['pairs']} test pairs; "
                f"median verified matches: negatives {r['neg_median']}, positives "
                f"{r['pos_median']} ({r['seconds']} s)",
                flush=True,
            )


if __name__ == "__main__":
    main()
