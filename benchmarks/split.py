"""split on generated input: 1,000,000 candidate pairs over 222 scenes (16 of them test).

    python benchmarks/split.py [--pairs 1000000] [--scenes 222] [--flips] [--profile]

Scene folders get pairs.parquet, flip/pairs.parquet, images.parquet and a small JPEG per
photo. images.parquet gives each photo's size and dHash, as every source stage writes them
now; ``--old-scenes`` leaves them out, as in scenes made before (the leakage check then hashes
every photo the sets write). Two figures, each a whole command in a child process: "cold",
with an empty dHash cache (a fresh ``XDG_CACHE_HOME``), and "warm", into another new
manifest folder after the same scenes were split before. Prints seconds and peak RSS of each.

    python benchmarks/split.py --runs 3        # alternating cold and warm, median and spread
"""

from __future__ import annotations

import argparse
import hashlib
import io
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
from PIL import Image

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from doppel_data import registry
from doppel_data.images.hashes import dhash_hex
from doppel_data.scene import schemas
from doppel_data.scene.files import write_table
from doppel_data.scene.folder import FLIP_SUFFIX, Scene
from doppel_data.stages.flip.config import FlipConfig
from doppel_data.stages.mine_pairs.config import MineConfig
from doppel_data.stages.split import runner as split


def make_scene(
    root: Path, name: str, n_pairs: int, rng: np.random.Generator, flips: bool, described: bool
) -> None:
    n_img = max(10, int(np.sqrt(n_pairs * 4)))
    ids = np.array([f"{name}:{k}" for k in range(n_img)], dtype=object)
    sha1 = np.array([hashlib.sha1(f"{name}:{k}".encode()).hexdigest() for k in range(n_img)])
    dirs = rng.choice(["north", "south"], n_img)
    a = rng.integers(0, n_img, n_pairs)
    b = (a + rng.integers(1, n_img, n_pairs)) % n_img
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    pairs = pd.DataFrame(
        {
            "scene": name,
            "image_a": ids[lo],
            "image_b": ids[hi],
            "n_kp_a": 4000,
            "n_kp_b": 4000,
            "n_raw_matches": rng.integers(1, 500, n_pairs),
            "n_inliers": rng.integers(0, 400, n_pairs),
            "config": "UNCALIBRATED",
            "direction_a": dirs[lo],
            "direction_b": dirs[hi],
        }
    ).drop_duplicates(["image_a", "image_b"])
    pairs["verified"] = pairs["n_inliers"] >= 15
    pairs["label"] = (pairs["direction_a"] == pairs["direction_b"]).astype("Int8")
    scene = root / name
    # the KNN filter's verdicts: about 1% of the images flagged (their pairs are left out)
    flagged = rng.random(n_img) < 0.01
    suspicious = pd.DataFrame(
        {
            "image_id": ids,
            "direction": dirs,
            "neighbour_directions": [[]] * n_img,
            "neighbours": [[]] * n_img,
            "agreement": np.nan,
            "flagged": flagged,
            "kept_by_geometry": False,
        }
    )
    write_table(
        pa.Table.from_pandas(suspicious, schema=schemas.SUSPICIOUS, preserve_index=False),
        scene / "suspicious.parquet",
    )
    write_table(
        pa.Table.from_pandas(
            pairs[schemas.PAIRS.names], schema=schemas.PAIRS, preserve_index=False
        ),
        scene / "pairs.parquet",
    )
    images = pd.DataFrame({k: None for k in schemas.IMAGES.names}, index=range(n_img))
    images["image_id"], images["sha1"], images["status"] = ids, sha1, "ok"
    images["local_path"] = [f"images/{s}.jpg" for s in sha1]
    images["license"], images["artist"] = "CC BY-SA 4.0", "A. Photographer"  # the rule keeps
    described_as(images, write_photos(scene, images["local_path"], rng), described)
    write_table(
        pa.Table.from_pandas(images, schema=schemas.IMAGES, preserve_index=False),
        scene / "images.parquet",
    )
    registry.complete("mine-pairs", MineConfig(), Scene(scene))  # as if mined here
    if flips:
        write_flips(Scene(scene), pairs, images, rng, described)


def described_as(images: pd.DataFrame, photos: list[bytes], described: bool) -> None:
    """Each photo's size and dHash in its row, as every source stage writes them now; none
    (``--old-scenes``) as in scenes made before."""
    images["local_bytes"] = [len(p) for p in photos] if described else None
    images["dhash"] = [dhash_hex(p) for p in photos] if described else None


PHOTO_SIZE = (160, 120)  # small JPEGs: the cost per file (open, header, decode) dominates


def write_photos(scene: Path, paths: pd.Series, rng: np.random.Generator) -> list[bytes]:
    """A distinct JPEG per photo: random grey blocks (so no two hash alike) and noise; the
    files' bytes."""
    (scene / "images").mkdir(parents=True, exist_ok=True)
    out = []
    for rel in paths:
        blocks = rng.integers(0, 256, (6, 8), dtype=np.uint8)
        grey = Image.fromarray(blocks).resize(PHOTO_SIZE, Image.Resampling.BILINEAR)
        noise = rng.normal(0, 6, (*PHOTO_SIZE[::-1], 3))
        pixels = np.clip(np.asarray(grey, float)[..., None] + noise, 0, 255).astype(np.uint8)
        buf = io.BytesIO()
        Image.fromarray(pixels).save(buf, "JPEG", quality=85)
        (scene / rel).parent.mkdir(parents=True, exist_ok=True)
        (scene / rel).write_bytes(buf.getvalue())
        out.append(buf.getvalue())
    return out


def write_flips(
    scene: Scene,
    pairs: pd.DataFrame,
    images: pd.DataFrame,
    rng: np.random.Generator,
    described: bool,
) -> None:
    """As flip writes them: a mirror of image_b for a sample of the positives."""
    pos = pairs[pairs["label"] == 1]
    flips = pos.sample(min(len(pos), 2000), random_state=int(rng.integers(2**31))).copy()
    flips["image_b"] = flips["image_b"] + FLIP_SUFFIX
    flips["label"], flips["source"], flips["flipped"] = 0, "flip", "b"
    flips["label"] = flips["label"].astype("Int8")
    mirrored = images.copy()
    mirrored["image_id"] = mirrored["image_id"] + FLIP_SUFFIX
    mirrored["local_path"] = "flip/" + mirrored["local_path"]
    described_as(mirrored, write_photos(scene.root, mirrored["local_path"], rng), described)
    write_table(
        pa.Table.from_pandas(mirrored, schema=schemas.IMAGES, preserve_index=False),
        scene.flip_images,
    )
    write_table(
        pa.Table.from_pandas(
            flips[schemas.FLIP_PAIRS.names], schema=schemas.FLIP_PAIRS, preserve_index=False
        ),
        scene.flip_pairs,
    )
    registry.complete("flip", FlipConfig(), scene)


def split_command(scenes: Path, landmarks: Path, out: Path, code: Path | None) -> list[str]:
    """The whole command; ``code``: run another checkout's doppel_data (the reference)."""
    run = ["-m", "doppel_data.cli"] if code is None else ["-c", RUN_FROM.format(code=str(code))]
    return [
        sys.executable,
        *run,
        "split",
        "--scenes",
        str(scenes),
        "--landmarks",
        str(landmarks),
        "--phash-threshold",
        "2",
        "--out",
        str(out),
    ]


RUN_FROM = (
    "import sys; sys.path.insert(0, {code!r}); sys.argv[0] = 'doppel-data'; "
    "from doppel_data.cli import app; sys.exit(app())"
)


def timed(cmd: list[str], cache_home: Path) -> tuple[float, float]:
    """Seconds and peak RSS (MiB) of one whole command, with its own ``XDG_CACHE_HOME``."""
    env = os.environ | {"XDG_CACHE_HOME": str(cache_home)}
    t = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, env=env)
    _, status, usage = os.wait4(proc.pid, 0)
    seconds = time.perf_counter() - t
    if status:
        raise SystemExit(f"{' '.join(cmd)} failed ({status})")
    return seconds, usage.ru_maxrss / 1024


def same_as_first(out: Path, first: Path) -> None:
    """Every run writes the same sets, byte for byte (the reference's runs included)."""
    for name in split.SETS:
        if (out / f"{name}.parquet").read_bytes() != (first / f"{name}.parquet").read_bytes():
            raise SystemExit(f"{out / name}.parquet differs from {first / name}.parquet")


def spread(values: list[float]) -> str:
    return f"median {np.median(values):.2f} s (min {min(values):.2f}, max {max(values):.2f})"


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--pairs", type=int, default=1_000_000)
    parser.add_argument("--scenes", type=int, default=222)
    parser.add_argument("--runs", type=int, default=1, help="cold and warm runs, alternating")
    parser.add_argument("--profile", action="store_true", help="then profile one warm run")
    parser.add_argument(
        "--flips", action="store_true", help="training scenes get mirrored pairs too (flip's files)"
    )
    parser.add_argument(
        "--old-scenes",
        action="store_true",
        help="scenes as made before source stages kept each photo's size and dHash",
    )
    parser.add_argument("--keep", type=Path, help="write the input here and keep it (no run)")
    parser.add_argument("--input", type=Path, help="a folder --keep wrote: split it, again")
    parser.add_argument(
        "--reference", type=Path, help="another checkout: its split runs alternately with this"
    )
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        base = args.input or args.keep or work
        root, lm = base / "scenes", base / "landmarks.csv"
        if args.input is None:
            write_input(root, lm, args)
        if args.keep:
            out = args.keep / "manifest"
            command = " ".join(split_command(root, lm, out, None))
            print(f"input in {args.keep}; split it with: {command}")
            return
        codes = {"this": None} | ({"reference": args.reference} if args.reference else {})
        warm_cache = {name: work / f"warm-cache-{name}" for name in codes}
        for name, code in codes.items():  # the same scenes split before, once
            timed(split_command(root, lm, work / f"prime-{name}", code), warm_cache[name])
        figures: dict[str, list[tuple[float, float]]] = {}
        for k in range(args.runs):
            for name, code in codes.items():
                cold = work / f"cold-cache-{name}-{k}"
                for kind, cache in (("cold", cold), ("warm", warm_cache[name])):
                    out = work / f"out-{name}-{kind}-{k}"
                    figure = timed(split_command(root, lm, out, code), cache)
                    figures.setdefault(f"{name} {kind}", []).append(figure)
                    same_as_first(out, work / "out-this-cold-0")
                    print(f"run {k + 1} {name} {kind}: {figure[0]:.2f} s, {figure[1]:,.0f} MiB")
        sizes = {s: len(pd.read_parquet(out / f"{s}.parquet")) for s in split.SETS}
        if args.profile:
            profile(split_command(root, lm, work / "profiled", None), warm_cache["this"], work)
    print(f"{args.pairs:,} candidate pairs over {args.scenes} scenes, whole command; rows {sizes}")
    for key, values in figures.items():
        peak = max(v[1] for v in values)
        print(f"  {key}: {spread([v[0] for v in values])}, peak RSS {peak:,.0f} MiB")


def write_input(root: Path, landmarks: Path, args: argparse.Namespace) -> None:
    """The generated scenes (16 test) and their landmark list."""
    rng = np.random.default_rng(0)
    names = [f"scene_{k:03d}" for k in range(args.scenes)]
    for k, name in enumerate(names):
        flips = args.flips and k >= 16
        make_scene(root, name, args.pairs // args.scenes, rng, flips, not args.old_scenes)
    landmarks.write_text(
        "scene,category,split\n"
        + "".join(f"{n},x,{'test' if k < 16 else 'train'}\n" for k, n in enumerate(names))
    )


def profile(cmd: list[str], cache_home: Path, work: Path) -> None:
    import pstats

    prof = work / "split.prof"
    env = os.environ | {"XDG_CACHE_HOME": str(cache_home)}
    subprocess.run(
        [cmd[0], "-m", "cProfile", "-o", str(prof), *cmd[1:]],
        check=True,
        stdout=subprocess.DEVNULL,
        env=env,
    )
    pstats.Stats(str(prof)).sort_stats("cumulative").print_stats(40)
    pstats.Stats(str(prof)).sort_stats("tottime").print_stats(25)


if __name__ == "__main__":
    main()
