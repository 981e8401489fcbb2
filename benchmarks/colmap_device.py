"""SIFT extraction (images/s) and matching (pairs/s): the CPU against CUDA, in one run.

    python benchmarks/colmap_device.py [--views 10] [--buildings 3] [--features 8192]
    python benchmarks/colmap_device.py --photos ../shared/data/sacre_coeur [more folders]

With --photos, the JPEG files of those folders are used instead of a synth scene (real
Internet photos have more features than synth renders, so they cost more a pair).

CUDA runs only where pycolmap is a CUDA build (``pip install 'doppel-data[cuda]'``, see
docs/scale.md) and sees a GPU; elsewhere the script says so and prints the CPU figures. Each
device fills its own copy of the database from scratch; matching is exhaustive over the scene.
"""

from __future__ import annotations

import argparse
import itertools
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from doppel_data import registry
from doppel_data.colmap import features
from doppel_data.colmap.database import Database
from doppel_data.colmap.options import ColmapConfig
from doppel_data.stages.sources import synth


def cuda_available() -> tuple[bool, str]:
    import pycolmap

    if not pycolmap.has_cuda:
        return False, "this pycolmap build has no CUDA"
    try:
        import torch  # only to count devices; pycolmap has no query of its own

        if not torch.cuda.is_available():
            return False, "pycolmap has CUDA but no GPU is visible"
    except ImportError:
        pass
    return True, ""


def measure(
    device: str, scene: Path, names: list[str], features_max: int, db: Path
) -> tuple[float, float]:
    config = ColmapConfig(device=device, max_num_features=features_max)
    t = time.perf_counter()
    features.extract_missing(config, db, scene, names)
    extract = time.perf_counter() - t
    pairs = list(itertools.combinations(sorted(names), 2))
    t = time.perf_counter()
    features.match_missing(config, db, pairs)
    match = time.perf_counter() - t
    return len(names) / extract, len(pairs) / match


def images(tmp: Path, args: argparse.Namespace) -> tuple[Path, list[str]]:
    """The scene folder and its image names: a synth scene, or copies of real photos."""
    if not args.photos:
        cfg = synth.SynthConfig(scene="dev", seed=3, views=args.views, buildings=args.buildings)
        scene = registry.call("synth", cfg, tmp)
        return scene, sorted(pd.read_parquet(scene / "images.parquet")["local_path"])
    scene = tmp / "photos"
    (scene / "images").mkdir(parents=True)
    for k, folder in enumerate(args.photos):
        for photo in sorted(folder.glob("*.[jJ][pP][gG]")):
            shutil.copy(photo, scene / "images" / f"{k}_{photo.name}")
    return scene, sorted(f"images/{p.name}" for p in (scene / "images").iterdir())


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--views", type=int, default=10)
    parser.add_argument("--buildings", type=int, default=3)
    parser.add_argument("--features", type=int, default=8192)
    parser.add_argument("--photos", type=Path, nargs="*", default=[])
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        scene, names = images(Path(tmp), args)
        n_pairs = len(names) * (len(names) - 1) // 2
        print(f"{len(names)} images, {n_pairs:,} pairs, up to {args.features:,} SIFT features")
        rates = {}
        ok, why = cuda_available()
        for device in ("cpu", "cuda") if ok else ("cpu",):
            db = Path(tmp) / f"{device}.db"
            rates[device] = measure(device, scene, names, args.features, db)
            kp = np.mean(list(Database(db).keypoint_counts().values()))
            print(
                f"{device}: extraction {rates[device][0]:.2f} images/s, matching "
                f"{rates[device][1]:.1f} pairs/s ({kp:,.0f} keypoints an image)"
            )
        if ok:
            (ce, cm), (ge, gm) = rates["cpu"], rates["cuda"]
            print(f"cuda / cpu: extraction x{ge / ce:.1f}, matching x{gm / cm:.1f}")
        else:
            print(f"cuda: not measured ({why})")


if __name__ == "__main__":
    main()
