"""The review page with 1,000 flagged images: listing, first render, and stepping by key.

    python benchmarks/review_page.py [--images 1000] [--steps 100]

A generated scene (noise JPEGs of 800 x 600, pairs and the filter's votes written directly,
every image flagged with 5 neighbours) is served by `doppel-data review`; headless Chromium
opens it and presses "n" through the queue, waiting each time until the new item's
thumbnails have loaded. Needs chromium and chromium-driver (Debian).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import requests
from PIL import Image

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from doppel_data.scene import schemas
from doppel_data.scene.files import write_table
from tests.browser import chromium


def make(scene: Path, n: int) -> None:
    rng = np.random.default_rng(0)
    (scene / "images").mkdir(parents=True)
    ids = [f"x:{i}" for i in range(n)]
    dirs = np.where(np.arange(n) % 2 == 0, "north", "south")
    for i in range(n):
        pixels = rng.integers(0, 255, (600 // 8, 800 // 8, 3), dtype=np.uint8)
        Image.fromarray(pixels).resize((800, 600)).save(scene / "images" / f"{i}.jpg")
    images = pd.DataFrame(
        {
            "image_id": ids,
            "local_path": [f"images/{i}.jpg" for i in range(n)],
            "sha1": None,
            "direction": dirs,
            "status": "ok",
        }
    )
    write_table(
        pa.Table.from_pandas(images, schemas.IMAGES_READ, preserve_index=False),
        scene / "images.parquet",
    )
    nbrs = [[ids[(i + k) % n] for k in range(1, 6)] for i in range(n)]
    rows = [
        {
            "scene": scene.name,
            "image_a": min(ids[i], b),
            "image_b": max(ids[i], b),
            "n_kp_a": 900,
            "n_kp_b": 900,
            "n_raw_matches": 100,
            "n_inliers": 50,
            "config": "CALIBRATED",
            "verified": True,
            "direction_a": None,
            "direction_b": None,
            "label": None,
        }
        for i in range(n)
        for b in nbrs[i]
    ]
    pairs = pd.DataFrame(rows).drop_duplicates(["image_a", "image_b"])
    write_table(
        pa.Table.from_pandas(pairs, schemas.PAIRS, preserve_index=False), scene / "pairs.parquet"
    )
    suspicious = pd.DataFrame(
        {
            "image_id": ids,
            "direction": dirs,
            "neighbours": nbrs,
            "neighbour_directions": [
                [str(dirs[(i + k) % n]) for k in range(1, 6)] for i in range(n)
            ],
            "agreement": 0.0,
            "flagged": True,
            "kept_by_geometry": False,
        }
    )
    write_table(
        pa.Table.from_pandas(suspicious, schemas.SUSPICIOUS, preserve_index=False),
        scene / "suspicious.parquet",
    )


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--images", type=int, default=1000)
    parser.add_argument("--steps", type=int, default=100)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        scenes = Path(tmp) / "scenes"
        make(scenes / "big", args.images)
        server = subprocess.Popen(
            [sys.executable, "-m", "doppel_data.cli", "review", str(scenes)],
            stdout=subprocess.PIPE,
            text=True,
        )
        try:
            address = server.stdout.readline().strip()
            t = time.perf_counter()
            n = len(requests.get(address + "api/items", timeout=60).json()["items"])
            listing = time.perf_counter() - t
            loaded = (
                "return document.images.length == 6 && Array.from(document.images)"
                ".every(i => i.complete && i.naturalWidth > 0) && "
                "document.getElementById('where').textContent.split(' ')[0];"
            )
            with chromium(Path(tmp) / "profile") as browser:
                t = time.perf_counter()
                browser.get(address)
                browser.wait(lambda: browser.run(loaded) == "1", 120)
                first = time.perf_counter() - t
                t = time.perf_counter()
                for step in range(2, args.steps + 2):
                    browser.press("n")
                    browser.wait(lambda step=step: browser.run(loaded) == str(step), 60)
                per_step = (time.perf_counter() - t) / args.steps
        finally:
            server.terminate()
            server.wait(10)
    print(
        f"{n:,} items: listing {listing:.2f} s, page ready {first:.2f} s, "
        f"{per_step * 1000:.0f} ms a step (key press to 6 thumbnails shown), "
        f"{args.steps} steps"
    )


if __name__ == "__main__":
    main()
