"""Wrong labels in the written sets: synth scenes with planted misfiles, mined and split with
the defaults, counted against ``true_direction`` (the figures of docs/mine.md).

For each difficulty, ``--scenes`` synth scenes of 24 photos (12 a side) with 1 to 3 misfiles
each, and ``--clean`` scenes a difficulty with none (pooled as the group "clean"); one scene
of each group is a test scene. Every scene runs ``mine-pairs --max-image-size 640`` (its
database is kept in ``--cache``: a second run extracts and matches nothing, it only judges
again), then ``split`` with its defaults and with ``--include-suspicious``. Per group, pooled
over its scenes:

- wrong: the share of the written pairs (train and test) whose label is not the truth's;
- kept: the correctly labelled pairs of the train scenes that the default split writes, over
  those ``--include-suspicious`` writes (a test set is a balanced draw, redrawn whenever a
  photo leaves its scene, so it is not compared);
- AP written / AP clean: the SIFT-inlier AP (``n_inliers`` against the true label, pooled) of
  the written sets and of the truth-clean sets (every pair ``--include-suspicious`` writes
  whose label is right). Written above clean means the filter made the sets easier;
- misfiles found / photos wrongly flagged, and the estimate of the wrong-label share (the
  judge's, in the mine-pairs marker) beside the truth.

    python benchmarks/label_noise.py --cache label-noise --seeds 100
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
from sklearn.metrics import average_precision_score

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from doppel_data import registry
from doppel_data.labels.landmarks import write_landmarks
from doppel_data.scene import markers
from doppel_data.scene.folder import Scene
from doppel_data.stages.mine_pairs.config import MineConfig
from doppel_data.stages.sources.synth import SynthConfig
from doppel_data.stages.split.config import SplitConfig

DIFFICULTIES = (0.6, 0.75, 0.87)
SETS = ("train", "test")
VIEWS = 12  # photos a side


def plan(first_seed: int, n_scenes: int, n_clean: int) -> list[dict]:
    """Every scene's group, difficulty, seed, misfiles and split; the first of a group tests."""
    rows = []
    for g, difficulty in enumerate(DIFFICULTIES):
        for k in range(n_scenes + n_clean):
            seed = first_seed + 1000 * g + k
            clean = k >= n_scenes
            rows.append(
                {
                    "group": "clean" if clean else f"{difficulty:g}",
                    "difficulty": difficulty,
                    "seed": seed,
                    "mislabel": 0 if clean else 1 + seed % 3,
                    "split": "test" if k == 0 or (g == 0 and k == n_scenes) else "train",
                }
            )
    return rows


def scene_name(row: dict) -> str:
    return f"d{row['difficulty']:g}_m{row['mislabel']}_s{row['seed']}"


def mine(root: Path, row: dict, rule: str) -> Scene:
    """A synth scene rendered once, mined at 640 px (the database makes a rerun cheap)."""
    name = scene_name(row)
    scene = Scene(root / name)
    if not scene.images.is_file():
        config = SynthConfig(
            scene=name,
            seed=row["seed"],
            views=VIEWS,
            mislabel=row["mislabel"],
            difficulty=row["difficulty"],
        )
        registry.call("synth", config, root)
    registry.call("mine-pairs", MineConfig(max_image_size=640, rule=rule), scene)
    return scene


def written(manifest: Path) -> pd.DataFrame:
    frames = [pd.read_parquet(manifest / f"{s}.parquet") for s in SETS]
    return pd.concat(frames, ignore_index=True)


def with_truth(pairs: pd.DataFrame, truth: dict[str, str]) -> pd.DataFrame:
    pairs = pairs.copy()
    same = pairs["image_a"].map(truth) == pairs["image_b"].map(truth)
    pairs["truth"] = same.astype(int)
    pairs["right"] = pairs["label"] == pairs["truth"]
    return pairs


def ap(pairs: pd.DataFrame) -> float:
    if pairs["truth"].nunique() < 2:
        return float("nan")
    return float(average_precision_score(pairs["truth"], pairs["n_inliers"]))


def estimate(scene: Scene) -> float | None:
    """The judge's estimated wrong-label share of the scene, from the mine-pairs marker."""
    found = markers.read(scene.root, "mine-pairs")
    summary = (found or {}).get("summary", {})
    value = summary.get("label_noise", {}).get("estimate")
    return None if value is None else float(value)


def group_rows(plan_rows: list[dict], scenes: dict[str, Scene], out: Path) -> list[dict]:
    default, everything = written(out / "manifest"), written(out / "manifest-all")
    truth, flags = {}, {}
    for scene in scenes.values():
        images = scene.read_images()
        truth |= dict(zip(images["image_id"], images["true_direction"], strict=True))
        flags[scene.name] = scene.flagged()
    default, everything = with_truth(default, truth), with_truth(everything, truth)
    rows = []
    for group in dict.fromkeys(r["group"] for r in plan_rows):
        members = [r for r in plan_rows if r["group"] == group]
        names = {scene_name(r) for r in members}
        train = {scene_name(r) for r in members if r["split"] == "train"}
        mine_d, all_d = (
            default[default["scene"].isin(names)],
            everything[everything["scene"].isin(names)],
        )
        kept_num = mine_d[mine_d["scene"].isin(train) & mine_d["right"]]
        kept_den = all_d[all_d["scene"].isin(train) & all_d["right"]]
        planted = found = false_flags = correct = 0
        estimates, truths = [], []
        for name in sorted(names):
            images = scenes[name].read_images()
            wrong = set(images["image_id"][images["direction"] != images["true_direction"]])
            planted += len(wrong)
            found += len(wrong & flags[name])
            false_flags += len(flags[name] - wrong)
            correct += len(images) - len(wrong)
            est = estimate(scenes[name])
            scene_pairs = mine_d[mine_d["scene"] == name]
            if est is not None:
                estimates.append(est)
                truths.append(1 - scene_pairs["right"].mean() if len(scene_pairs) else 0.0)
        rows.append(
            {
                "group": group,
                "scenes": len(names),
                "misfiles": planted,
                "found": found,
                "false flags": f"{false_flags}/{correct}",
                "pairs": len(mine_d),
                "wrong": f"{1 - mine_d['right'].mean():.2%}",
                "wrong (all)": f"{1 - all_d['right'].mean():.2%}",
                "kept": f"{len(kept_num) / max(len(kept_den), 1):.1%}",
                "AP written": f"{ap(mine_d):.3f}",
                "AP clean": f"{ap(all_d[all_d['right']]):.3f}",
                "estimate": f"{np.mean(estimates):.2%}" if estimates else "-",
                "true share": f"{np.mean(truths):.2%}" if truths else "-",
            }
        )
    return rows


def split_both(root: Path, landmarks: Path, out: Path) -> None:
    for folder, include in (("manifest", False), ("manifest-all", True)):
        config = SplitConfig(scenes=root, landmarks=landmarks, include_suspicious=include)
        registry.call("split", config, out / folder)


def markdown(rows: list[dict]) -> str:
    head = list(rows[0])
    lines = [head, ["---"] * len(head), *[[str(r[k]) for k in head] for r in rows]]
    return "\n".join("| " + " | ".join(line) + " |" for line in lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cache", type=Path, required=True, help="scenes and manifests, kept")
    parser.add_argument("--seeds", type=int, default=100, help="first seed of the plan")
    parser.add_argument("--scenes", type=int, default=16, help="scenes with misfiles a difficulty")
    parser.add_argument("--clean", type=int, default=2, help="scenes with none a difficulty")
    parser.add_argument("--json", type=Path, help="also write every scene's figures here")
    parser.add_argument(
        "--rule",
        nargs="+",
        default=["evidence"],
        help="filter rules to measure in turn on the same scenes (margin: the rule before)",
    )
    args = parser.parse_args()
    t = time.perf_counter()
    rows = plan(args.seeds, args.scenes, args.clean)
    root = args.cache / f"seeds{args.seeds}" / "scenes"
    root.mkdir(parents=True, exist_ok=True)
    landmarks = write_landmarks(
        [{"scene": scene_name(r), "category": scene_name(r), "split": r["split"]} for r in rows],
        root.parent / "landmarks.csv",
    )
    print(f"seeds from {args.seeds}: {args.scenes} scenes with misfiles and {args.clean} clean")
    print("a difficulty, 24 photos each")
    tables = {}
    for rule in args.rule:
        scenes = {scene_name(r): mine(root, r, rule) for r in rows}
        split_both(root, landmarks, root.parent)
        tables[rule] = group_rows(rows, scenes, root.parent)
        print(f"\nrule {rule} ({time.perf_counter() - t:.0f} s)")
        print(markdown(tables[rule]))
    if args.json:
        args.json.write_text(json.dumps(tables, indent=1))


if __name__ == "__main__":
    main()
