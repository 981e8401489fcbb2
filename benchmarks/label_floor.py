"""What no judge of pixels can find: misfiled synth photos that show nothing of their side.

    python benchmarks/label_floor.py [--seeds 100] [--scenes 16]

At difficulty d the two facades of a synth building share their frieze and the lower part's
4x2 grid of cells, each cell repainted on the second facade with chance 1 - 0.75 d (0.35 at
0.87): a photo that sees none of the repainted cells is the same photo of either facade. For
the scenes of ``benchmarks/label_noise.py`` (the same plan and seeds), every misfiled photo
is rendered again from the same random state with the other facade, and the two renders are
compared pixel by pixel (the noise, light and background are the same draws): a photo whose
renders agree everywhere, or in all but a sliver, cannot be told from a photo of the side it
is filed under, by matches or by anything else. Prints, per difficulty, the misfiles, those
identical to the other side's, and those that differ in under 1% of their pixels; and the
share of the written pairs such a misfile's pairs make, at the documented pairs a misfile
gives (docs/mine.md).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from doppel_data.stages.sources import synth
from doppel_data.stages.sources.synth import FACADES, SynthConfig

sys.path.insert(0, str(Path(__file__).resolve().parent))

from label_noise import DIFFICULTIES, VIEWS, plan

SLIVER = 0.01  # under this share of a photo's pixels differing: a sliver, not evidence


def differing_share(row: dict) -> list[float]:
    """For each misfiled photo of a plan row: the share of its pixels that differ between
    its render and the render of the same draws with the other facade."""
    config = SynthConfig(
        scene="x",
        seed=row["seed"],
        views=VIEWS,
        mislabel=row["mislabel"],
        difficulty=row["difficulty"],
    )
    # the draws of synth.run, in its order (the camera places have a generator of their own)
    rng = np.random.default_rng(config.seed)
    fronts = [
        synth.facades(config.seed * 1000 + b, config.difficulty) for b in range(config.buildings)
    ]
    per_building = config.views * len(FACADES)
    n = per_building * config.buildings
    wrong = set(rng.choice(n, size=config.mislabel, replace=False).tolist())
    shares = []
    for k in range(n):
        building, j = divmod(k, per_building)
        truth = FACADES[j // config.views]
        state = rng.bit_generator.state
        photo = synth.render(fronts[building][truth], rng, config.width, config.difficulty)
        if k not in wrong:
            continue
        again = np.random.default_rng()
        again.bit_generator.state = state
        other = FACADES[1 - FACADES.index(truth)]
        twin = synth.render(fronts[building][other], again, config.width, config.difficulty)
        differ = np.any(np.asarray(photo) != np.asarray(twin), axis=2)
        shares.append(float(differ.mean()))
    return shares


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=100, help="first seed of the plan")
    parser.add_argument("--scenes", type=int, default=16, help="scenes with misfiles a difficulty")
    parser.add_argument(
        "--pairs-per-misfile",
        type=float,
        default=0.6,
        help="written pairs a missed misfile makes wrong, in percent of a group's (docs/mine.md)",
    )
    args = parser.parse_args()
    rows = [r for r in plan(args.seeds, args.scenes, 0) if r["mislabel"]]
    print(f"seeds from {args.seeds}, {args.scenes} scenes a difficulty")
    print("| difficulty | misfiles | identical to the other side | differ in < 1% of pixels |")
    print("|---|---|---|---|")
    for difficulty in DIFFICULTIES:
        shares = [s for r in rows if r["difficulty"] == difficulty for s in differing_share(r)]
        same = sum(s == 0 for s in shares)
        sliver = sum(s < SLIVER for s in shares)
        floor = sliver * args.pairs_per_misfile
        print(
            f"| {difficulty:g} | {len(shares)} | {same} | {sliver} (about {floor:.1f}% of the "
            "written pairs wrong, whatever the judge) |"
        )


if __name__ == "__main__":
    main()
