"""Match files per second: the COLMAP matcher, and LoFTR on the CPU and (where one is) CUDA.

Makes a small synth dataset, splits it, then times ``doppel-data matches`` in-process on
fresh caches. LoFTR runs with ``--weights`` when given, else with random weights (the speed
is the same; the matches are not). Prints pairs per second of each, measured in one run.

    python benchmarks/matches.py [--pairs 16] [--weights outdoor_ds.ckpt] [--batch 4]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from doppel_data.matches import stage as matches
from doppel_data.matches.config import MatchesConfig
from doppel_data.mine import stage as mine
from doppel_data.sources import synth
from doppel_data.split import stage as split
from doppel_data.split.config import SplitConfig


def dataset(root: Path, pairs: int) -> Path:
    scenes = root / "scenes"
    for name, seed in (("a", 1), ("b", 2)):
        scene = synth.run(synth.SynthConfig(scene=name, seed=seed, views=5, difficulty=0.0),
                          scenes)  # fmt: skip
        mine.run(mine.MineConfig(max_num_features=2048), scene)
    lm = root / "lm.csv"
    lm.write_text("scene,category,split\na,synth:1,test\nb,synth:2,test\n")
    config = SplitConfig(scenes=scenes, landmarks=lm, test_pairs=pairs)
    return split.run(config, root / "manifest")


def timed(config: MatchesConfig) -> tuple[int, float]:
    t = time.perf_counter()
    matches.run(config)
    rows = matches.manifest_rows(config.manifest_dir)
    return rows["pair_id"].nunique(), time.perf_counter() - t


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=16)
    parser.add_argument("--weights", type=Path)
    parser.add_argument("--batch", type=int, default=4)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        manifest = dataset(root, args.pairs)
        n, s = timed(MatchesConfig(manifest_dir=manifest, matcher="colmap", cache=root / "c0"))
        print(f"colmap: {n} pairs in {s:.1f} s, {n / s:.1f} pairs/s", flush=True)
        weights = args.weights
        if weights is None:
            import kornia.feature
            import torch

            weights = root / "random.ckpt"
            torch.save(kornia.feature.LoFTR(pretrained=None).state_dict(), weights)
        import torch

        devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
        for device in devices:
            cfg = MatchesConfig(manifest_dir=manifest, matcher="loftr", weights=weights,
                                device=device, batch=args.batch, cache=root / device)  # fmt: skip
            n, s = timed(cfg)
            print(f"loftr on {device}: {n} pairs in {s:.1f} s (model load included), "
                  f"{n / s:.2f} pairs/s", flush=True)  # fmt: skip
        if len(devices) == 1:
            print("no CUDA device here: run this on a GPU machine for the CUDA figure")


if __name__ == "__main__":
    main()
