"""MegaScenes at its real size, on generated input: the whole command, seconds and peak RSS.

    python benchmarks/megascenes.py discover [--rows 8800000] [--scenes 430000]
    python benchmarks/megascenes.py import [--images 2000] [--geometries 200000]
    python benchmarks/megascenes.py models [--images 10000] [--points 1000000] [--track 20]

``discover``: an index of 8.8M rows over 430,000 scenes and about 1.5M subcategories (3% of
the scenes with north and south facades; names with "est", "ost" and "sur" inside words, which
the vectorised filter must let through to the rules and the rules must refuse), then
``doppel-data discover --megascenes`` on it. ``import``: a local mirror of one scene with
2,000 pictures (small JPEGs, so that copying them is not the figure) and a COLMAP database of
200,000 two-view geometries (blobs of 64 matches: the reader never opens them), then
``doppel-data megascenes``: labels, the copy of the database and pictures, pairs, the filter.
``models``: the same mirror of 10,000 pictures with a published model (``reconstruct/000/001/
colmap/0``) of 1M points seen by 20 images each (20M observations; each point by images near
one another in the scene, as in a real model, so each image shares points with about 200
others), then ``doppel-data megadepth --megascenes`` with ``--max-pairs 10`` (so matching the
pairs is not the figure): the model's fetch from the mirror, its reading, every pair's overlap,
the copies and sides, the sample, the pictures and their matching.
"""

from __future__ import annotations

import argparse
import gc
import io
import json
import resource
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

LICENSES = ["CC BY-SA 4.0", "CC BY 2.0", "Public domain", "CC0", "All rights reserved", ""]


def _run(args: list[str]) -> tuple[float, float]:
    """Seconds and peak RSS (GB) of ``doppel-data ARGS`` as a new process."""
    t = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "doppel_data.cli", *args], capture_output=True)
    seconds = time.perf_counter() - t
    if proc.returncode != 0:
        sys.exit(proc.stderr.decode()[-3000:])
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1e6  # kB -> GB
    return seconds, peak


def make_index(root: Path, rows: int, scenes: int, rng: np.random.Generator) -> None:
    meta = root / "metadata"
    meta.mkdir(parents=True)
    cats = [f"Scene_{k}" for k in range(scenes)]
    kinds = [
        "{}_at_night",
        "Interior_of_{}",
        "Details_of_{}",
        "Forest_near_{}",
        "Post_office_of_{}",
        "Views_of_{}_from_the_surroundings",
    ]
    names, owner = list(cats), list(range(scenes))  # the main category holds photos too
    for k, cat in enumerate(cats):
        sides = ("North_facade_of_{}", "South_facade_of_{}") if k % 33 == 0 else ()
        for pattern in (*sides, *kinds[: 1 + k % 4]):
            names.append(pattern.format(cat))
            owner.append(k)
    owner_arr = np.array(owner)
    sub_codes = np.sort(rng.integers(0, len(names), rows))  # scene by scene, as published
    cat_codes = owner_arr[sub_codes]
    table = pa.table(
        {
            "cat": pa.DictionaryArray.from_arrays(pa.array(cat_codes, pa.int32()), pa.array(cats)),
            "subcat": pa.DictionaryArray.from_arrays(
                pa.array(sub_codes, pa.int32()), pa.array(names)
            ),
            "image": pa.array([f"0/pictures/{k}.jpg" for k in range(rows)]),
            "image_name": pa.array([f"{k}.jpg" for k in range(rows)]),
            "width": pa.array(rng.integers(600, 4000, rows)),
            "height": pa.array(rng.integers(600, 4000, rows)),
            "license_id": pa.DictionaryArray.from_arrays(
                pa.array(rng.integers(0, len(LICENSES), rows), pa.int32()),
                pa.array([str(x) for x in LICENSES]),
            ),
            "license_url": pa.nulls(rows, pa.string()),
            "license_short_name": pa.DictionaryArray.from_arrays(
                pa.array(rng.integers(0, len(LICENSES), rows), pa.int32()), pa.array(LICENSES)
            ),
            "usage_terms": pa.nulls(rows, pa.string()),
        }
    )
    pq.write_table(table, meta / "images_index.parquet", row_group_size=1_000_000)
    (meta / "categories.json").write_text(json.dumps({c: k for k, c in enumerate(cats)}))
    print(
        f"index: {rows:,} rows, {scenes:,} scenes, {len(names):,} subcategories, "
        f"{(meta / 'images_index.parquet').stat().st_size / 1e6:.0f} MB"
    )


def discover(args: argparse.Namespace) -> None:
    """One index, then ``--runs`` whole commands (with ``--reference``: another checkout's,
    alternating), each with its own seconds and peak RSS; every run's list the same."""
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "bucket"
        make_index(root, args.rows, args.scenes, np.random.default_rng(0))
        codes = {"this": None} | ({"reference": args.reference} if args.reference else {})
        figures: dict[str, list[tuple[float, float]]] = {name: [] for name in codes}
        first = None
        for k in range(args.runs):
            for name, code in codes.items():
                out = Path(tmp) / f"candidates-{name}-{k}.csv"
                argv = ["discover", "--megascenes", "--root", str(root), "--out", str(out)]
                figures[name].append(_timed(argv, code))
                first = first or out.read_bytes()
                if out.read_bytes() != first:
                    sys.exit(f"{out} differs from the first run's list")
                print(
                    f"run {k + 1} {name}: {figures[name][-1][0]:.2f} s, "
                    f"{figures[name][-1][1]:.2f} GB",
                    flush=True,
                )
        found = first.decode().count("\n") - 1 if first else 0
        for name, values in figures.items():
            secs = [v[0] for v in values]
            print(
                f"discover --megascenes ({name}): median {np.median(secs):.2f} s (min "
                f"{min(secs):.2f}, max {max(secs):.2f}), peak RSS {max(v[1] for v in values):.2f}"
                f" GB, {found:,} scenes"
            )


RUN_FROM = (
    "import sys; sys.path.insert(0, {code!r}); sys.argv[0] = 'doppel-data'; "
    "from doppel_data.cli import app; sys.exit(app())"
)


def _timed(args: list[str], code: Path | None) -> tuple[float, float]:
    """Seconds and peak RSS (GB) of one whole command; ``code``: another checkout's."""
    import os

    run = ["-m", "doppel_data.cli"] if code is None else ["-c", RUN_FROM.format(code=str(code))]
    t = time.perf_counter()
    cmd = [sys.executable, *run, *args]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _, status, usage = os.wait4(proc.pid, 0)
    seconds = time.perf_counter() - t
    if status:
        sys.exit(f"doppel-data {' '.join(args)} failed ({status})")
    return seconds, usage.ru_maxrss / 1e6  # kB -> GB


def make_scene(root: Path, images: int, geometries: int, rng: np.random.Generator) -> list[str]:
    """A mirror of scene 1: index rows, subcats.json, pictures and (with ``geometries``) the
    database; the pictures' names as COLMAP has them."""
    from PIL import Image

    subs = ["North_facade_of_Big_Scene", "South_facade_of_Big_Scene"]
    pictures = root / "images" / "000" / "001" / "commons"
    buf = io.BytesIO()
    Image.fromarray(rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)).save(buf, "JPEG")
    rows, names = [], []
    for k in range(images):
        sub, file = subs[k % 2], f"Photo_{k}.jpg"
        dest = pictures / sub / "0" / "pictures" / file
        dest.parent.mkdir(parents=True, exist_ok=True)
        dest.write_bytes(buf.getvalue())
        names.append(f"commons/{sub}/0/pictures/{file}")
        rows.append(
            {
                "cat": "Big_Scene",
                "subcat": sub,
                "image": f"0/pictures/{file}",
                "image_name": file,
                "width": 64,
                "height": 48,
                "license_id": "cc-by-4.0",
                "license_url": None,
                "license_short_name": "CC BY 4.0",
                "usage_terms": None,
            }
        )
    meta = root / "metadata"
    (meta / "subcat" / "000" / "001").mkdir(parents=True)
    pq.write_table(pa.Table.from_pylist(rows), meta / "images_index.parquet")
    (meta / "categories.json").write_text(json.dumps({"Big_Scene": 1}))
    graph = {"Big_Scene": subs, subs[0]: [], subs[1]: []}
    (meta / "subcat" / "000" / "001" / "subcats.json").write_text(
        json.dumps({"main_category": "Big_Scene", "graph": graph, "frontier": []})
    )
    if geometries:
        db = root / "databases" / "main" / "000" / "001" / "database.db"
        make_database(db, names, geometries, rng)
    return names


def make_database(db: Path, names: list[str], geometries: int, rng: np.random.Generator) -> None:
    import pycolmap

    db.parent.mkdir(parents=True)
    pycolmap.Database.open(db).close()  # COLMAP's own schema
    con = sqlite3.connect(db)
    con.execute("INSERT INTO cameras VALUES (1, 1, 64, 48, ?, 0)", (np.zeros(3).tobytes(),))
    kp = np.zeros((1000, 6), np.float32).tobytes()
    con.executemany(
        "INSERT INTO images (image_id, name, camera_id) VALUES (?, ?, 1)",
        [(k + 1, n) for k, n in enumerate(names)],
    )
    con.executemany(
        "INSERT INTO keypoints VALUES (?, 1000, 6, ?)", [(k + 1, kp) for k in range(len(names))]
    )
    n = len(names)
    a = rng.integers(1, n + 1, geometries * 2)
    b = rng.integers(1, n + 1, geometries * 2)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    ids = np.unique((lo * 2147483647 + hi)[lo != hi])[:geometries]
    blob = np.zeros((64, 2), np.uint32).tobytes()
    con.executemany("INSERT INTO matches VALUES (?, 64, 2, ?)", [(int(i), blob) for i in ids])
    inliers = rng.integers(0, 64, len(ids))
    con.executemany(
        "INSERT INTO two_view_geometries (pair_id, rows, cols, data, config) "
        "VALUES (?, ?, 2, ?, 3)",
        [(int(i), int(r), blob[: int(r) * 8]) for i, r in zip(ids, inliers, strict=True)],
    )
    con.commit()
    con.close()
    print(
        f"database: {n:,} images, {len(ids):,} two-view geometries, "
        f"{db.stat().st_size / 1e6:.0f} MB"
    )


def import_scene(args: argparse.Namespace) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "bucket"
        make_scene(root, args.images, args.geometries, np.random.default_rng(0))
        out = Path(tmp) / "scenes"
        seconds, peak = _run(
            [
                "megascenes",
                "1",
                "--root",
                str(root),
                "--out",
                str(out),
                "--cache",
                str(Path(tmp) / "cache"),
            ]
        )
        pairs = pq.read_metadata(out / "megascenes_1" / "pairs.parquet").num_rows
        print(f"megascenes import: {seconds:.1f} s, peak RSS {peak:.2f} GB, {pairs:,} pairs")


def make_tracks(args: argparse.Namespace, rng: np.random.Generator) -> np.ndarray:
    """Each point seen by ``--track`` distinct images among 200 neighbours of one image."""
    window, chunk = 200, 100_000
    out = np.empty((args.points, args.track), np.int64)
    for at in range(0, args.points, chunk):
        n = min(chunk, args.points - at)
        centre = rng.integers(0, args.images, n)
        near = np.argsort(rng.random((n, window)), axis=1)[:, : args.track]
        out[at : at + n] = (centre[:, None] + near - window // 2) % args.images
    return out


def models(args: argparse.Namespace) -> None:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from tests.colmap_models import write_model

    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "bucket"
        names = make_scene(root, args.images, 0, rng)
        model = root / "reconstruct" / "000" / "001" / "colmap" / "0"
        write_model(model, names, make_tracks(args, rng), size=(64, 48))
        # the child's peak is read from RUSAGE_CHILDREN, which counts what a forked child
        # shares of this process before it execs: nothing big may be left here
        gc.collect()
        size = sum(f.stat().st_size for f in model.iterdir()) / 1e6
        print(
            f"model: {args.images:,} images, {args.points:,} points, "
            f"{args.points * args.track:,} observations, {size:,.0f} MB"
        )
        out = Path(tmp) / "md"
        cache = str(Path(tmp) / "cache")
        command = ["megadepth", "--megascenes", "1", "--root", str(root), "--out", str(out)]
        seconds, peak = _run([*command, "--cache", cache, "--max-pairs", "10"])
        marker = json.loads((out / "megascenes_1" / ".doppel" / "megadepth.json").read_text())
        found = marker["summary"]["models"][0]
        print(
            f"megadepth --megascenes: {seconds:.1f} s, peak RSS {peak:.2f} GB; "
            f"{found['candidates']:,} candidate pairs in range, {found['cross_side']:,} "
            f"across sides, {marker['summary']['positives']} positives written"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    sub = parser.add_subparsers(dest="what", required=True)
    d = sub.add_parser("discover")
    d.add_argument("--rows", type=int, default=8_800_000)
    d.add_argument("--scenes", type=int, default=430_000)
    d.add_argument("--runs", type=int, default=1, help="whole commands, one after another")
    d.add_argument("--reference", type=Path, help="another checkout, run alternately")
    i = sub.add_parser("import")
    i.add_argument("--images", type=int, default=2000)
    i.add_argument("--geometries", type=int, default=200_000)
    m = sub.add_parser("models")
    m.add_argument("--images", type=int, default=10_000)
    m.add_argument("--points", type=int, default=1_000_000)
    m.add_argument("--track", type=int, default=20)
    args = parser.parse_args()
    {"discover": discover, "import": import_scene, "models": models}[args.what](args)


if __name__ == "__main__":
    main()
