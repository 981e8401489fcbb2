"""export --format hf on a generated manifest: 100,000 pairs over 2,000 photos.

    python benchmarks/export_hf.py [--pairs 100000] [--images 2000] [--side 320]

Writes a manifest folder by hand (random-block JPEGs, images.parquet with credits fields,
the four set files), then times `doppel-data export --format hf` and, on the same manifest in
the same run, `--format doppelgangers` (links, no image bytes read), each as its own process.
Prints seconds, peak RSS and the shards' size.
"""

from __future__ import annotations

import argparse
import io
import json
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

from doppel_data.scene import schemas
from doppel_data.scene.files import write_table

SHARE = {"train": 0.4, "train_flip": 0.2, "train_megadepth": 0.3, "test": 0.1}


def photo(rng: np.random.Generator, side: int) -> bytes:
    small = rng.integers(0, 255, (side * 3 // 64, side // 16, 3), dtype=np.uint8)
    im = Image.fromarray(small).resize((side, side * 3 // 4), Image.Resampling.BILINEAR)
    buf = io.BytesIO()
    im.save(buf, "JPEG", quality=90)
    return buf.getvalue()


def make(root: Path, n_pairs: int, n_images: int, side: int) -> Path:
    rng = np.random.default_rng(0)
    scenes = root / "scenes"
    n_scenes = 20
    per = n_images // n_scenes
    for s in range(n_scenes):
        folder = scenes / f"s{s:02d}"
        (folder / "images").mkdir(parents=True)
        rows = []
        for k in range(per):
            (folder / "images" / f"{k:05d}.jpg").write_bytes(photo(rng, side))
            rows.append(
                {
                    "image_id": f"commons:{s * per + k}",
                    "title": f"File:S{s} {k}.jpg",
                    "description_url": f"https://commons.wikimedia.org/wiki/File:S{s}_{k}.jpg",
                    "license": "CC BY-SA 4.0",
                    "artist": f"Photographer {k}",
                    "license_url": "https://creativecommons.org/licenses/by-sa/4.0",
                    "sha1": f"{s:04d}{k:036d}",
                }
            )
        pd.DataFrame(rows).to_parquet(folder / "images.parquet")
    manifest = root / "manifest"
    (manifest / "data").mkdir(parents=True)
    (manifest / "data" / "scenes").symlink_to(scenes)
    for set_name, share in SHARE.items():
        n = int(n_pairs * share)
        sc = rng.integers(0, n_scenes, n)
        a, b = rng.integers(0, per, n), rng.integers(0, per, n)
        df = pd.DataFrame(
            {
                "pair_id": [f"{set_name}{i:08d}" for i in range(n)],
                "split": "train",
                "set": set_name,
                "scene": [f"s{x:02d}" for x in sc],
                "image_a": [f"commons:{x * per + y}" for x, y in zip(sc, a, strict=True)],
                "image_b": [f"commons:{x * per + y}" for x, y in zip(sc, b, strict=True)],
                "path_a": [
                    f"scenes/s{x:02d}/images/{y:05d}.jpg" for x, y in zip(sc, a, strict=True)
                ],
                "path_b": [
                    f"scenes/s{x:02d}/images/{y:05d}.jpg" for x, y in zip(sc, b, strict=True)
                ],
                "sha1_a": "0" * 40,
                "sha1_b": "0" * 40,
                "label": rng.integers(0, 2, n).astype("int8"),
                "n_raw_matches": 100,
                "n_inliers": 50,
                "n_kp_a": 4000,
                "n_kp_b": 4000,
                "source": "natural",
                "flipped": None,
            }
        )
        write_table(
            pa.Table.from_pandas(df, schema=schemas.MANIFEST, preserve_index=False),
            manifest / f"{set_name}.parquet",
        )
    (manifest / "card.json").write_text(json.dumps({"publish": {"name": "bench"}}))
    return manifest


def timed(*args: str) -> tuple[float, float]:
    """Seconds and peak RSS (MB) of one command, run as its own process."""
    t = time.perf_counter()
    with tempfile.TemporaryFile() as err:
        proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=err)
        _, status, usage = os.wait4(proc.pid, 0)
        seconds = time.perf_counter() - t
        if status != 0:
            err.seek(0)
            raise SystemExit(f"{' '.join(args)} failed: {err.read().decode()[-2000:]}")
    return seconds, usage.ru_maxrss / 1024


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--pairs", type=int, default=100_000)
    parser.add_argument("--images", type=int, default=2_000)
    parser.add_argument("--side", type=int, default=320)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(dir=Path(__file__).parent) as tmp:
        manifest = make(Path(tmp), args.pairs, args.images, args.side)
        cmd = [sys.executable, "-m", "doppel_data.cli", "export", str(manifest)]
        hf_s, hf_mb = timed(*cmd, "--format", "hf", "--out", f"{tmp}/hf")
        shards = sorted(Path(tmp, "hf", "data").glob("*.parquet"))
        size = sum(p.stat().st_size for p in shards) / 1e9
        dg_s, dg_mb = timed(*cmd, "--format", "doppelgangers", "--out", f"{tmp}/dg")
    print(f"{args.pairs:,} pairs, {args.images:,} photos of {args.side} px")
    print(
        f"export --format hf:            {hf_s:7.1f} s, peak RSS {hf_mb:6.0f} MB, "
        f"{len(shards)} shards, {size:.2f} GB ({size * 1e3 / hf_s:.0f} MB/s)"
    )
    print(f"export --format doppelgangers: {dg_s:7.1f} s, peak RSS {dg_mb:6.0f} MB (links)")
    print(f"hf / doppelgangers: {hf_s / dg_s:.1f}x the time")


if __name__ == "__main__":
    main()
