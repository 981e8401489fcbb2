"""Retrieval and candidate selection on a COLMAP database of 20,000 images: time, peak RSS.

    python benchmarks/retrieval_scale.py [--images 20000] [--features 1024] [--k 50]

No extraction: the database is written through pycolmap with synthetic SIFT-like
descriptors (non-negative, L2 norm about 512, uint8). Images come in places of 50; half of an
image's descriptors are noisy copies of its place's 2,000 "landmark" descriptors, half of a
background shared by every place, so the pairs that should be matched are known: the 49
others of each place. The candidates step runs in a fresh process (the one mine-pairs runs:
retrieval, then the candidates file), so its peak RSS is its own.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

PLACE = 50  # images a place
POOL = 2000  # landmark descriptors a place


def sift_like(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.gamma(0.5, 1.0, (n, 128)).astype(np.float32)
    v *= 512 / np.linalg.norm(v, axis=1, keepdims=True)
    return np.clip(v, 0, 255)


def make(db_path: Path, images: int, features: int) -> list[str]:
    """Write the database; returns the image names."""
    import pycolmap

    rng = np.random.default_rng(0)
    background = sift_like(rng, 50_000)
    db_path.parent.mkdir(parents=True, exist_ok=True)
    db = pycolmap.Database.open(str(db_path))
    camera = pycolmap.Camera.create_from_model_name(1, "SIMPLE_RADIAL", 1000.0, 1024, 768)
    camera_id = db.write_camera(camera)
    names = [f"images/{i:06d}.jpg" for i in range(images)]
    pool = None
    t = time.perf_counter()
    for i, name in enumerate(names):
        if i % PLACE == 0:
            pool = sift_like(rng, POOL)
        own = pool[rng.integers(0, POOL, features // 2)]
        other = background[rng.integers(0, len(background), features - features // 2)]
        d = np.concatenate([own, other]) + rng.normal(0, 6, (features, 128)).astype(np.float32)
        image_id = db.write_image(pycolmap.Image(name=name, camera_id=camera_id))
        db.write_keypoints(image_id, rng.uniform(0, 1024, (features, 2)).astype(np.float32))
        descriptors = np.clip(d, 0, 255).astype(np.uint8)
        db.write_descriptors(
            image_id, pycolmap.FeatureDescriptors(pycolmap.FeatureExtractorType.SIFT, descriptors)
        )
        if (i + 1) % 2000 == 0:
            print(f"  wrote {i + 1:,} images ({time.perf_counter() - t:.0f} s)", flush=True)
    db.close()
    return names


def candidates(scene: Path, k: int) -> None:
    """In its own process: what mine-pairs does between extraction and matching."""
    from doppel_data.scene.folder import Scene
    from doppel_data.stages.mine_pairs import runner as mine

    names = json.loads((scene / "names.json").read_text())
    t = time.perf_counter()
    path = mine.candidates_file(mine.MineConfig(exhaustive_max=10, k=k), Scene(scene), names)
    seconds = time.perf_counter() - t
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps({"seconds": seconds, "peak_mib": peak, "file": str(path)}))


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--images", type=int, default=20_000)
    parser.add_argument("--features", type=int, default=1024)
    parser.add_argument("--k", type=int, default=50)
    parser.add_argument("--candidates", type=Path, help=argparse.SUPPRESS)  # the child
    args = parser.parse_args()
    if args.candidates:
        candidates(args.candidates, args.k)
        return
    with tempfile.TemporaryDirectory() as tmp:
        scene = Path(tmp) / "big"
        t = time.perf_counter()
        names = make(scene / "colmap" / "database.db", args.images, args.features)
        size = (scene / "colmap" / "database.db").stat().st_size / 2**30
        print(
            f"database: {args.images:,} images x {args.features:,} descriptors, {size:.1f} GiB, "
            f"written in {time.perf_counter() - t:.0f} s"
        )
        (scene / "names.json").write_text(json.dumps(names))
        child = [sys.executable, __file__, "--candidates", str(scene), "--k", str(args.k)]
        out = subprocess.run(child, capture_output=True, text=True, check=True)
        result = json.loads(out.stdout.strip().splitlines()[-1])
        found = np.loadtxt(result["file"], dtype=str, ndmin=2)
        a = np.array([int(x[7:13]) for x in found[:, 0]])
        b = np.array([int(x[7:13]) for x in found[:, 1]])
        same = int((a // PLACE == b // PLACE).sum())
        want = args.images // PLACE * PLACE * (PLACE - 1) // 2
        print(
            f"retrieval + candidates file (k={args.k}): {result['seconds']:.0f} s, peak RSS "
            f"{result['peak_mib']:,.0f} MiB; {len(found):,} candidate pairs"
        )
        print(f"recovers {same:,}/{want:,} = {same / want:.3f} of the same-place pairs")


if __name__ == "__main__":
    main()
