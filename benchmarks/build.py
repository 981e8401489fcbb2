"""build over 8 synth scenes: 1 and 2 local workers and Ray, as ratios measured in one run.

python benchmarks/build.py [--scenes 8]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from doppel_data import registry
from doppel_data.stages.build import runner as build

TOML = (
    "[synth]\nviews = 5\ndifficulty = 0.0\n\n[mine-pairs]\nmax_num_features = 2048\n\n"
    "[flip]\nmax_pairs = 10\n"
)


def timed(cfg: build.BuildConfig, out: Path) -> float:
    t = time.perf_counter()
    registry.call("build", cfg, out)
    return time.perf_counter() - t


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--scenes", type=int, default=8)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        lm = root / "lm.csv"
        rows = [f"s{k},synth:{k},{'test' if k == 0 else 'train'}\n" for k in range(args.scenes)]
        lm.write_text("scene,category,split\n" + "".join(rows))
        (root / "b.toml").write_text(TOML)
        base = {"landmarks": lm, "config": root / "b.toml"}
        one = timed(build.BuildConfig(**base, workers=1), root / "w1")
        two = timed(build.BuildConfig(**base, workers=2), root / "w2")
        import ray

        ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
        rayed = timed(build.BuildConfig(**base, executor="ray", mine_cpus=1), root / "ray")
        ray.shutdown()
    print(f"{args.scenes} synth scenes: local 1 worker {one:.1f} s")
    print(f"local 2 workers {two:.1f} s (ratio {two / one:.2f} of 1 worker)")
    print(f"Ray, 2 CPUs {rayed:.1f} s (ratio {rayed / one:.2f} of 1 worker)")


if __name__ == "__main__":
    main()
