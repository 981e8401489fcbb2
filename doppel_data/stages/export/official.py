"""The layouts of the official Doppelgangers code and of Doppelgangers++.

``pairs_metadata/{train_pairs_noflip,train_pairs_flip,train_pairs_megadepth,test_pairs}.npy``:
object arrays, rows ``[image_0 (str), image_1 (str), label (int), number_of_SIFT_matches (int)]``
with paths relative to ``<images>/{train_set_noflip,train_set_flip,train_megadepth,test_set}/``,
where ``<images>`` is ``images`` (Doppelgangers) or ``doppelgangers/images``
(Doppelgangers++, whose loader joins ``ROOT/doppelgangers/images/<set folder>/<path>`` and
skips every row with ``gif`` anywhere in a path: such names are written with ``GIF`` instead).
The flip set is ``train`` plus ``train_flip`` (its config reads it alone, plus MegaDepth).
Mirrored images live in folders named ``flip_...``, which is how that code knows them.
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

from doppel_data.errors import UsageError
from doppel_data.progress import progress_bar
from doppel_data.publish.manifest import TEST, TRAIN, TRAIN_FLIP, TRAIN_MEGADEPTH, image_name
from doppel_data.scene.files import read_checked
from doppel_data.stages.export import credits
from doppel_data.stages.export.common import Exported
from doppel_data.stages.export.config import ExportConfig

log = logging.getLogger(__name__)

# official file -> (image folder, manifest sets); a set's files are those of its first folder
LAYOUT = {
    "train_pairs_noflip": ("train_set_noflip", (TRAIN,)),
    "train_pairs_flip": ("train_set_flip", (TRAIN, TRAIN_FLIP)),
    "train_pairs_megadepth": ("train_megadepth", (TRAIN_MEGADEPTH,)),
    "test_pairs": ("test_set", (TEST,)),
}

# the official configs read matches from these folders (MegaDepth's differs from its images')
MATCH_FOLDERS = {
    "train_pairs_noflip": "train_set_noflip",
    "train_pairs_flip": "train_set_flip",
    "train_pairs_megadepth": "train_set_megadepth",
    "test_pairs": "test_set",
}

IMAGES = {"doppelgangers": "images", "doppelgangers-plusplus": "doppelgangers/images"}


def match_files(config: ExportConfig, manifests: dict[str, pd.DataFrame]) -> dict[str, str]:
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


def _place(src: Path, dst: Path, copy: bool) -> None:
    if dst.exists() or dst.is_symlink():
        return
    dst.parent.mkdir(parents=True, exist_ok=True)
    if copy:
        shutil.copy2(src, dst)
    else:
        os.symlink(src, dst)


def _name(row_path: str, image_id: str, plusplus: bool) -> str:
    name = image_name(row_path, image_id)
    return name.replace("gif", "GIF") if plusplus else name


def write(config: ExportConfig, manifests: dict[str, pd.DataFrame], out: Path) -> Exported:
    """The ``.npy`` files and the image folders of ``config.format`` in ``out``."""
    matches = match_files(config, manifests) if config.matches else None
    images, plusplus = IMAGES[config.format], config.format == "doppelgangers-plusplus"
    catalog, done = credits.Catalog(config.manifest_dir / "data"), Exported()
    (out / "pairs_metadata").mkdir(parents=True, exist_ok=True)
    for name, (folder, sets) in LAYOUT.items():
        df = pd.concat([manifests[s] for s in sets], ignore_index=True).drop_duplicates("pair_id")
        rows = np.empty((len(df), 4), dtype=object)
        with progress_bar(f"exporting {name}", total=len(df)) as advance:
            for i, r in enumerate(df.itertuples(index=False)):
                a, b = _name(r.path_a, r.image_a, plusplus), _name(r.path_b, r.image_b, plusplus)
                for rel, path, image_id, src in (
                    (a, r.path_a, r.image_a, r.abs_path_a),
                    (b, r.path_b, r.image_b, r.abs_path_b),
                ):
                    key = f"{images}/{folder}/{rel}"
                    _place(Path(src), out / key, config.copy)
                    done.credit(catalog, key, path, image_id)
                rows[i] = [a, b, int(r.label), int(r.n_inliers)]
                if matches is not None:
                    dst = out / "loftr_matches" / MATCH_FOLDERS[name] / f"{i}.npy"
                    _place(Path(matches[r.pair_id]), dst, config.copy)
                advance(1)
        np.save(out / "pairs_metadata" / f"{name}.npy", rows, allow_pickle=True)
        log.info("%s: %s pairs", name, f"{len(df):,}")
    for folder, sets in LAYOUT.values():
        for s in (s for s in sets if s not in done.files):
            done.files[s] = (
                _files(manifests[s], "a", f"{images}/{folder}", plusplus),
                _files(manifests[s], "b", f"{images}/{folder}", plusplus),
            )
    return done


def _files(df: pd.DataFrame, side: str, prefix: str, plusplus: bool) -> list[str]:
    pairs = zip(df[f"path_{side}"], df[f"image_{side}"], strict=True)
    return [f"{prefix}/{_name(path, image_id, plusplus)}" for path, image_id in pairs]
