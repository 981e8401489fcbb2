"""The mislabel filter's rules against synth truth: flagged, false-flag rate, precision and
recall per rule and difficulty, pooled over seeds (the table in docs/mine.md).

Renders synth scenes of ``2 x --views`` photos with ``--mislabel`` planted misfiles at each
``--difficulty`` (and, at the default difficulty, the same scenes with none planted), mines
them once at 640 px (kept in ``--cache``, so a second run only judges), then judges every
scene with each rule from its pairs.parquet, as the filter does, and counts against
``true_direction``.

    python benchmarks/filter_rules.py --seeds 23-34 --cache filter-scenes
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np
import pandas as pd

from doppel_data import registry
from doppel_data.scene.folder import Scene
from doppel_data.stages.mine_pairs import knn
from doppel_data.stages.mine_pairs import runner as mine
from doppel_data.stages.mine_pairs.config import FilterConfig
from doppel_data.stages.sources import synth

RULES = ("paper", "margin")


def seeds(text: str) -> list[int]:
    first, _, last = text.partition("-")
    return list(range(int(first), int(last or first) + 1))


def mined(root: Path, difficulty: float, mislabel: int, seed: int, views: int) -> Scene:
    """A synth scene mined at 640 px, made once (``root/views<V>/<scene>``)."""
    name = f"d{difficulty:g}_m{mislabel}_s{seed}"
    scene = Scene(root / f"views{views}" / name)
    if not scene.pairs.is_file():
        config = synth.SynthConfig(
            scene=name, seed=seed, views=views, mislabel=mislabel, difficulty=difficulty
        )
        registry.call("synth", config, scene.root.parent)
        registry.call("mine-pairs", mine.MineConfig(max_image_size=640), scene)
    return scene


def verdicts(scene: Scene, rule: str) -> tuple[np.ndarray, np.ndarray]:
    """The rule's flags and the truth (misfiled or not) of the scene's judged images."""
    images = scene.read_images()
    images = images[(images["status"] == "ok") & images["direction"].notna()]
    images = images.drop_duplicates("local_path")
    config = dataclasses.replace(FilterConfig(), rule=rule)
    pairs = pd.read_parquet(scene.pairs)
    out = knn.judge(images["image_id"].tolist(), images["direction"].tolist(), pairs, config)
    return out["flagged"].to_numpy(bool), (
        images["direction"] != images["true_direction"]
    ).to_numpy()


def row(rule: str, difficulty: float, mislabel: int, scenes: list[Scene]) -> dict:
    flagged = right = wrong_flags = planted = correct = 0
    worst = 0.0
    for scene in scenes:
        flags, wrong = verdicts(scene, rule)
        flagged += int(flags.sum())
        right += int((flags & wrong).sum())
        wrong_flags += int((flags & ~wrong).sum())
        planted += int(wrong.sum())
        correct += int((~wrong).sum())
        worst = max(worst, float(flags.mean()))
    return {
        "rule": rule,
        "difficulty": difficulty,
        "planted": planted,
        "flagged": flagged,
        "false-flag rate": round(wrong_flags / max(correct, 1), 3),
        "precision": round(right / flagged, 2) if flagged else None,
        "recall": round(right / planted, 2) if planted else None,
        "most of one scene": f"{worst:.0%}",
    }


def markdown(rows: list[dict]) -> str:
    head = list(rows[0])
    cells = [["-" if r[k] is None else str(r[k]) for k in head] for r in rows]
    lines = [head, ["---"] * len(head), *cells]
    return "\n".join("| " + " | ".join(line) + " |" for line in lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="23-34", help="first-last seed, inclusive")
    parser.add_argument("--difficulty", type=float, nargs="+", default=[0.87, 0.75, 0.6])
    parser.add_argument("--views", type=int, default=12, help="photos per facade")
    parser.add_argument("--mislabel", type=int, default=2)
    parser.add_argument("--cache", type=Path, required=True, help="mined scenes, kept")
    args = parser.parse_args()
    t = time.perf_counter()
    cases = [(d, args.mislabel) for d in args.difficulty] + [(args.difficulty[0], 0)]
    rows = []
    for difficulty, mislabel in cases:
        scenes = [mined(args.cache, difficulty, mislabel, s, args.views) for s in seeds(args.seeds)]
        rows += [row(rule, difficulty, mislabel, scenes) for rule in RULES]
    print(f"seeds {args.seeds}, {2 * args.views} photos a scene, {args.mislabel} planted")
    print(markdown(rows))
    print(f"{time.perf_counter() - t:.0f} s")


if __name__ == "__main__":
    main()
