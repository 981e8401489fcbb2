"""An ids release and its hydration, on a local MediaWiki (needs the packages of dev/test.sh).

    python benchmarks/hydrate.py [--files 500] [--pairs 100000] [--reuploaded 10]

Crawls ``--files`` photos (benchmarks/crawl.py's wiki), pairs them all (adopt: no matching),
splits them into one training scene of at most ``--pairs`` pairs, exports ``--format ids``,
re-uploads ``--reuploaded`` of the photos (hydrate must find their older versions), then
hydrates into an empty folder. Prints the release's size, and the API requests per 1,000
files while hydrating (goal: at most 25, the crawl's).
"""

from __future__ import annotations

import argparse
import io
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
from PIL import Image

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.crawl import build
from doppel_data.scene import schemas
from tests.mediawiki.wiki import LocalWiki, available


def cli(*args: object, cwd: Path) -> float:
    t = time.perf_counter()
    cmd = [sys.executable, "-m", "doppel_data.cli", *map(str, args)]
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    if proc.returncode != 0:
        sys.exit(f"{args[0]} failed:\n{proc.stderr[-3000:]}")
    return time.perf_counter() - t


def all_pairs(scene: Path, limit: int) -> None:
    images = pd.read_parquet(scene / "images.parquet")
    images["license"], images["artist"] = "CC BY-SA 4.0", "A. Photographer"  # split keeps them
    table = pa.Table.from_pandas(images, schema=schemas.IMAGES, preserve_index=False)
    pq.write_table(table, scene / "images.parquet")
    ok = images[(images["status"] == "ok") & images["direction"].notna()]
    ok = ok.sort_values("image_id").reset_index(drop=True)
    i, j = np.triu_indices(len(ok), 1)
    keep = np.random.default_rng(0).permutation(len(i))[:limit]
    a, b = ok.iloc[i[keep]].reset_index(drop=True), ok.iloc[j[keep]].reset_index(drop=True)
    same = (a["direction"] == b["direction"]).to_numpy()
    pairs = pd.DataFrame(
        {
            "scene": a["scene"],
            "image_a": a["image_id"],
            "image_b": b["image_id"],
            "n_kp_a": 500,
            "n_kp_b": 500,
            "n_raw_matches": 80,
            "n_inliers": 40,
            "config": "UNCALIBRATED",
            "verified": True,
            "direction_a": a["direction"],
            "direction_b": b["direction"],
            "label": same.astype("int8"),
        }
    )
    pairs = pairs.sort_values(["image_a", "image_b"])
    table = pa.Table.from_pandas(pairs, schema=schemas.PAIRS, preserve_index=False)
    pq.write_table(table, scene / "pairs.parquet")


def reupload(wiki: LocalWiki, work: Path, n: int) -> None:
    folder = work / "again"
    folder.mkdir()
    rng = np.random.default_rng(1)
    for k in range(1, 2 * n, 2):  # odd files: the north side
        small = rng.integers(0, 255, (30, 40, 3), dtype=np.uint8)
        buf = io.BytesIO()
        Image.fromarray(small).resize((640, 480)).save(buf, "JPEG", quality=90)
        (folder / f"Bench {k:04d}.jpg").write_bytes(buf.getvalue())
        (folder / f"Bench {k:04d}.jpg.txt").write_text("[[Category:North facade of Bench Arch]]\n")
    wiki.php("importImages.php", "--comment-ext=txt", "--user=Admin", "--overwrite", str(folder))


def size(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--files", type=int, default=500)
    parser.add_argument("--pairs", type=int, default=100_000)
    parser.add_argument("--reuploaded", type=int, default=10)
    args = parser.parse_args()
    if not available():
        sys.exit("MediaWiki is not installed: run dev/test.sh once")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        wiki = LocalWiki(root / "wiki", workers=2)
        build(wiki, root / "work", args.files)
        wiki.start()
        try:
            api = ("--api-url", wiki.api_url)
            cli(
                "crawl",
                "Bench Arch",
                *api,
                "--width",
                "250",
                "--scene",
                "bench",
                "--out",
                "scenes",
                cwd=root,
            )
            all_pairs(root / "scenes" / "bench", args.pairs)
            cli("adopt", "scenes/bench", cwd=root)
            (root / "lm.csv").write_text("scene,category,split\nbench,Category:Bench Arch,train\n")
            cli(
                "split",
                "--scenes",
                "scenes",
                "--landmarks",
                "lm.csv",
                "--max-pairs",
                args.pairs,
                "--out",
                "manifest",
                cwd=root,
            )
            t_export = cli("export", "manifest", "--format", "ids", "--out", "release", cwd=root)
            reupload(wiki, root / "work", args.reuploaded)
            t_hydrate = cli("hydrate", "release", *api, "--out", "hydrated", cwd=root)
        finally:
            wiki.stop()
        report = json.loads((root / "hydrated" / "hydration.json").read_text())
        photos = len(pd.read_parquet(root / "release" / "images.parquet"))
        pairs = sum(len(pd.read_parquet(p)) for p in (root / "release" / "manifest").glob("*"))
        release = size(root / "release")
        print(
            f"ids release: {pairs:,} pairs, {photos:,} photos, {release / 1e6:.2f} MB "
            f"({release / pairs:.1f} bytes a pair), exported in {t_export:.1f} s"
        )
        per_photo = sum(
            (root / "release" / f).stat().st_size
            for f in ("images.parquet", "credits.csv", "CREDITS.md")
        )
        print(
            f"per photo: {per_photo / photos:.0f} bytes (images.parquet, credits.csv, CREDITS.md)"
        )
        per = 1000 * report["api_requests"] / photos
        print(
            f"hydrate: {report['counts']}, {report['api_requests']} API requests "
            f"({per:.1f} per 1,000 files), {t_hydrate:.1f} s"
        )


if __name__ == "__main__":
    main()
