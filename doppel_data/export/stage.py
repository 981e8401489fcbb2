"""``doppel-data export --format doppelgangers``: the layout the official training code reads.

``pairs_metadata/{train_pairs_noflip,train_pairs_flip,train_pairs_megadepth,test_pairs}.npy``:
object arrays, rows ``[image_0 (str), image_1 (str), label (int), number_of_SIFT_matches (int)]``
with paths relative to ``images/{train_set_noflip,train_set_flip,train_megadepth,test_set}/``.
The flip set is ``train`` plus ``train_flip`` (its config reads it alone, plus MegaDepth).
Mirrored images live in folders named ``flip_...``, which is how that code knows them.
``credits.csv`` and ``CREDITS.md`` credit every image file (:mod:`doppel_data.credits`).
With ``--matches``, ``loftr_matches/{train_set_noflip,train_set_flip,train_set_megadepth,
test_set}/<idx>.npy`` link the cached match file of row ``idx`` (``doppel-data matches``).
"""

from __future__ import annotations

import logging
import os
import shutil
from pathlib import Path

import numpy as np
import pandas as pd

from doppel_data import credits
from doppel_data.errors import UsageError
from doppel_data.export.config import ExportConfig
from doppel_data.manifest import SETS, read_manifest
from doppel_data.parquet_io import read_checked
from doppel_data.progress import progress_bar
from doppel_data.scene import is_flip, parse_manifest_path

log = logging.getLogger(__name__)

# official file -> (image folder, manifest sets)
LAYOUT = {
    "train_pairs_noflip": ("train_set_noflip", ("train",)),
    "train_pairs_flip": ("train_set_flip", ("train", "train_flip")),
    "train_pairs_megadepth": ("train_megadepth", ("train_megadepth",)),
    "test_pairs": ("test_set", ("test",)),
}


# the official configs read matches from these folders (MegaDepth's differs from its images')
MATCH_FOLDERS = {
    "train_pairs_noflip": "train_set_noflip", "train_pairs_flip": "train_set_flip",
    "train_pairs_megadepth": "train_set_megadepth", "test_pairs": "test_set",
}  # fmt: skip


def _match_files(config: ExportConfig, manifests: dict[str, pd.DataFrame]) -> dict[str, str]:
    """pair_id -> its cached match file, every pair of the manifest covered."""
    path = config.manifest_dir / f"matches_{config.matches}.parquet"
    hint = f"run doppel-data matches {config.manifest_dir} --matcher {config.matches}"
    index = read_checked(path, None, hint=hint)
    files = dict(zip(index["pair_id"], index["file"], strict=True))
    for s, df in manifests.items():
        missing = set(df["pair_id"]) - set(files)
        if missing:
            raise UsageError(f"{path}: {len(missing)} pairs of {s} have no matches; {hint}")
    absent = [f for f in set(files.values()) if not Path(f).is_file()]
    if absent:
        raise UsageError(f"{absent[0]}: a match file is gone from the cache; {hint}")
    return files


def image_name(row_path: str, image_id: str) -> str:
    """Path inside the set's image folder: <scene>/[flip_]images/<file>."""
    _, scene, local = parse_manifest_path(row_path)
    folder = "flip_images" if is_flip(image_id) else "images"
    return f"{scene}/{folder}/{Path(local).name}"


def _place(src: Path, dst: Path, copy: bool) -> None:
    if dst.exists() or dst.is_symlink():
        return
    dst.parent.mkdir(parents=True, exist_ok=True)
    if copy:
        shutil.copy2(src, dst)
    else:
        os.symlink(src, dst)


def run(config: ExportConfig, out_dir: Path) -> Path:
    """Write ``out_dir/pairs_metadata`` and ``out_dir/images``; returns ``out_dir``."""
    if config.format != "doppelgangers":
        raise UsageError(f"--format {config.format}: only 'doppelgangers' is supported")
    missing = [s for s in SETS if not (config.manifest_dir / f"{s}.parquet").is_file()]
    if missing:
        raise UsageError(f"{config.manifest_dir}: no {missing[0]}.parquet; run `doppel-data split`")
    manifests = {s: read_manifest(config.manifest_dir, s) for s in SETS}  # all checked first
    match_files = _match_files(config, manifests) if config.matches else None
    meta = out_dir / "pairs_metadata"
    meta.mkdir(parents=True, exist_ok=True)
    catalog = credits.Catalog(config.manifest_dir / "data")
    credited: dict[str, dict[str, object]] = {}
    for name, (folder, sets) in LAYOUT.items():
        frames = [manifests[s] for s in sets]
        df = pd.concat(frames, ignore_index=True).drop_duplicates("pair_id")
        rows = np.empty((len(df), 4), dtype=object)
        with progress_bar(f"exporting {name}", total=len(df)) as advance:
            for i, r in enumerate(df.itertuples(index=False)):
                a, b = image_name(r.path_a, r.image_a), image_name(r.path_b, r.image_b)
                _place(Path(r.abs_path_a), out_dir / "images" / folder / a, config.copy)
                _place(Path(r.abs_path_b), out_dir / "images" / folder / b, config.copy)
                for rel, path, image_id in ((a, r.path_a, r.image_a), (b, r.path_b, r.image_b)):
                    key = f"images/{folder}/{rel}"
                    if key not in credited:
                        credited[key] = catalog.row(key, path, image_id)
                rows[i] = [a, b, int(r.label), int(r.n_inliers)]
                if match_files is not None:
                    dst = out_dir / "loftr_matches" / MATCH_FOLDERS[name] / f"{i}.npy"
                    _place(Path(match_files[r.pair_id]), dst, config.copy)
                advance(1)
        np.save(meta / f"{name}.npy", rows, allow_pickle=True)
        log.info("%s: %s pairs", name, f"{len(df):,}")
    credits.write(out_dir, list(credited.values()))
    unknown = sum(1 for r in credited.values() if not r["license"])
    log.info("credits.csv: %s image files (%d without a license recorded)",
             f"{len(credited):,}", unknown)  # fmt: skip
    return out_dir
