"""How often evaluate's 95% intervals hold the true figure: a simulation.

    python benchmarks/evaluate_coverage.py [--trials 200] [--scenes 16] [--pairs 300]

A model's scores on each scene are drawn from two normal distributions (positives shifted by
a separation drawn per scene, so scenes differ in difficulty), half positives, as evaluate's
balanced test sets are. The true AP of each scene, and the true mean over scenes, are those
of the same distributions on 200,000 pairs a scene. Each trial draws a test set of
``--pairs`` pairs a scene, computes evaluate's intervals (doppel_data.scoring.metrics, 1,000
resamples) and counts whether they hold the truth: per scene, for the pooled set and for the
mean over scenes. Also: how often the paired difference's interval excludes 0 when two
models are equally good (its false-alarm rate).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from doppel_data.scoring import metrics as scoring


def draw(rng: np.random.Generator, seps: np.ndarray, n: int) -> tuple[np.ndarray, ...]:
    """Scene, label and score of ``n`` pairs a scene (half positives)."""
    scene = np.repeat(np.arange(len(seps)), n)
    y = np.tile(np.r_[np.ones(n // 2), np.zeros(n - n // 2)], len(seps)).astype(int)
    s = rng.normal(0, 1, len(y)) + y * seps[scene]
    return scene.astype(str), y, s


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--trials", type=int, default=200)
    parser.add_argument("--scenes", type=int, default=16)
    parser.add_argument("--pairs", type=int, default=300)
    parser.add_argument("--resamples", type=int, default=1000)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    seps = rng.uniform(0.8, 2.5, args.scenes)
    scene, y, s = draw(rng, seps, 200_000)
    truth = np.array([scoring.average_precision(y[scene == str(k)], s[scene == str(k)])
                      for k in range(args.scenes)])  # fmt: skip
    true_pooled, true_mean = scoring.average_precision(y, s), truth.mean()
    held = {"scene": 0, "pooled": 0, "mean": 0}
    false_alarm = 0
    widths = []
    for _ in range(args.trials):
        scene, y, s = draw(rng, seps, args.pairs)
        twin = rng.normal(0, 1, len(y)) + y * seps[scene.astype(int)]  # as good, other draws
        reps = scoring.bootstrap(
            scene, y, np.stack([s, twin]), args.resamples, int(rng.integers(1 << 30))
        )
        for k in range(args.scenes):
            low, high = scoring.interval(reps.scenes[str(k)]["ap"][0])
            held["scene"] += low <= truth[k] <= high
            widths.append(high - low)
        low, high = scoring.interval(reps.pooled["ap"][0])
        held["pooled"] += low <= true_pooled <= high
        low, high = scoring.interval(reps.mean["ap"][0])
        held["mean"] += low <= true_mean <= high
        low, high = scoring.interval(reps.mean["ap"][1] - reps.mean["ap"][0])
        false_alarm += low > 0 or high < 0
    n = args.trials
    print(f"{n} trials, {args.scenes} scenes of {args.pairs} pairs, {args.resamples} resamples")
    print(f"per-scene AP intervals hold the truth: {held['scene'] / (n * args.scenes):.3f} "
          f"(median width {100 * np.median(widths):.1f} points)")  # fmt: skip
    print(f"pooled AP: {held['pooled'] / n:.3f}; mean over scenes: {held['mean'] / n:.3f}")
    print(f"two equally good models called different: {false_alarm / n:.3f} (0.05 expected)")


if __name__ == "__main__":
    main()
