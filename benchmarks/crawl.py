"""Crawl benchmark on a local MediaWiki (needs the Debian packages of dev/test.sh).

Prints API requests per 1,000 files (goal: at most 25; a per-file imageinfo crawl makes over
1,000) and the download rate of the crawler at concurrency 2 as a ratio to a plain
``requests`` loop over the same thumbnail URLs, both measured in this one run.

    python benchmarks/crawl.py [--files 300] [--geo]

With ``--geo`` the root category has an ``{{Object location}}`` and every photo the EXIF GPS
position and heading of a camera on its side, half of them in no direction subcategory:
geometry is on, and the figure is the crawl's requests with EXIF and wikitext asked for.
"""

from __future__ import annotations

import argparse
import io
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
import requests
from PIL import Image

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from doppel_data import registry
from doppel_data.labels.exif import gps_exif
from doppel_data.labels.geo import destination
from doppel_data.stages.crawl import runner
from doppel_data.stages.crawl.config import CrawlConfig
from tests.mediawiki.wiki import LocalWiki, available

AT = (48.8738, 2.2950)


def build(wiki: LocalWiki, work: Path, n_files: int, geo: bool = False) -> None:
    wiki.install()
    where = f"{{{{Object location|{AT[0]}|{AT[1]}}}}}" if geo else ""
    wiki.edit("Category:Bench Arch", f"Benchmark landmark. {where}")
    sides = ["North facade of Bench Arch", "South facade of Bench Arch", "Bench Arch details"]
    for side in sides:
        wiki.edit(f"Category:{side}", "[[Category:Bench Arch]]")
    upload = work / "upload"
    upload.mkdir(parents=True)
    rng = np.random.default_rng(0)
    for i in range(n_files):
        small = rng.integers(0, 255, (30, 40, 3), dtype=np.uint8)
        im = Image.fromarray(small).resize((640, 480), Image.Resampling.BILINEAR)
        side = sides[0] if i % 2 else sides[1]
        extra = b""
        if geo:  # a camera on the photo's side; every other one filed only under the root
            bearing = (0 if i % 2 else 180) + float(rng.uniform(-25, 25))
            lat, lon = destination(*AT, bearing, float(rng.uniform(30, 300)))
            extra = gps_exif(lat, lon, (bearing + 180) % 360)
            side = "Bench Arch" if i % 4 < 2 else side
        buf = io.BytesIO()
        im.save(buf, "JPEG", quality=90, exif=extra)
        (upload / f"Bench {i:04d}.jpg").write_bytes(buf.getvalue())
        (upload / f"Bench {i:04d}.jpg.txt").write_text(f"[[Category:{side}]]\n")
    wiki.import_images(upload)
    wiki.run_jobs()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--files", type=int, default=300)
    parser.add_argument("--latency-ms", type=float, default=0, help="server delay per file")
    parser.add_argument("--geo", action="store_true", help="EXIF positions: geometry on")
    args = parser.parse_args()
    if not available():
        sys.exit("MediaWiki is not installed: run dev/test.sh once")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        wiki = LocalWiki(root / "wiki", workers=2)
        build(wiki, root / "work", args.files, args.geo)
        wiki.start()
        try:
            run(wiki, root, args.latency_ms)
        finally:
            wiki.stop()


def run(wiki: LocalWiki, root: Path, latency_ms: float) -> None:
    cfg = dict(category="Bench Arch", api_url=wiki.api_url, contact="bench@example.org", width=500)
    registry.call("crawl", CrawlConfig(**cfg), root / "warm")  # renders every thumbnail once
    timed: dict[str, float] = {}
    original = runner.download_all

    def download_all(*a, **kw):
        t = time.perf_counter()
        original(*a, **kw)
        timed["crawler"] = time.perf_counter() - t

    runner.download_all = download_all
    if latency_ms:
        wiki.set_rules([{"match": "#^/images/#", "do": "delay", "ms": latency_ms, "times": 10**9}])
    wiki.clear_log()
    scene_dir = registry.call("crawl", CrawlConfig(**cfg), root / "out")
    seen = wiki.requests_seen()
    api = sum(r["uri"].startswith("/api.php") for r in seen)
    df = pd.read_parquet(scene_dir / "images.parquet")
    urls = df.loc[df["status"] == "ok", "thumb_url"].tolist()
    wiki.clear_log()
    session = requests.Session()
    t = time.perf_counter()
    for url in urls:
        session.get(url, timeout=30).raise_for_status()
    timed["plain"] = time.perf_counter() - t
    print(f"files listed: {len(df)}, downloaded: {len(urls)}, latency {latency_ms:g} ms a file")
    print(f"API requests: {api} -> {1000 * api / len(df):.1f} per 1,000 files")
    if "label_source" in df and df["label_source"].notna().any():
        print("labels by source:", df["label_source"].value_counts().to_dict())
    crawler_rate, plain_rate = len(urls) / timed["crawler"], len(urls) / timed["plain"]
    print(
        f"downloads: crawler {crawler_rate:.0f} files/s (concurrency 2, decode + atomic write), "
        f"plain loop {plain_rate:.0f} files/s, ratio {crawler_rate / plain_rate:.2f}"
    )


if __name__ == "__main__":
    main()
