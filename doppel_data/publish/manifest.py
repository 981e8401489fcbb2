"""A manifest folder's sets, declared once and read in one place.

Training code reads one set with ``doppel_data.read_manifest(folder, set)``; every stage that
reads a manifest (report, matches, export, validate) takes its sets from :func:`read_sets`,
which first requires split's done marker.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

from doppel_data.errors import UsageError
from doppel_data.scene import markers
from doppel_data.scene.files import read_checked
from doppel_data.scene.folder import is_flip, parse_manifest_path
from doppel_data.scene.schemas import MANIFEST

if TYPE_CHECKING:  # split imports this module and never needs pandas (0.3 s)
    import pandas as pd

# the four sets split writes, MANIFEST_DIR/<set>.parquet: the only place their names are spelled
TRAIN = "train"  # natural pairs of the training scenes with natural negatives ("noflip")
TRAIN_FLIP = "train_flip"  # every training scene's positives and their mirrored negatives
TRAIN_MEGADEPTH = "train_megadepth"  # MegaDepth positives by overlap and their mirrors
TEST = "test"  # the test landmarks' natural pairs, balanced per scene
SETS = (TRAIN, TRAIN_FLIP, TRAIN_MEGADEPTH, TEST)
TRAIN_SETS = (TRAIN, TRAIN_FLIP, TRAIN_MEGADEPTH)


def read_manifest(
    manifest_dir: str | Path, set: str, columns: list[str] | None = None
) -> pd.DataFrame:
    """One set of a manifest folder, with ``abs_path_a`` and ``abs_path_b`` added; with
    ``columns``, those columns only (no absolute paths): a report of millions of pairs reads
    what it shows."""
    if set not in SETS:
        raise UsageError(f"set must be one of {SETS}, not {set!r}")
    folder = Path(manifest_dir)
    df = read_checked(
        folder / f"{set}.parquet", MANIFEST, hint=f"run doppel-data split {folder}", columns=columns
    )
    for side in ("a", "b"):
        if f"path_{side}" in df:
            for path in df[f"path_{side}"].unique():
                parse_manifest_path(path)  # refuses a path that leaves the dataset root
    if columns is None:
        root = str((folder / "data").resolve())
        for side in ("a", "b"):  # checked above: relative, no "..", no empty part
            df[f"abs_path_{side}"] = root + "/" + df[f"path_{side}"].astype(str)
    return df


def require_split(manifest_dir: str | Path) -> None:
    """Refuse (one line, exit 2) a folder split (or hydrate, for a release) did not finish
    writing: its sets may be half-written or from an older run."""
    folder = Path(manifest_dir)
    if not folder.is_dir():
        raise UsageError(f"{folder} is not a folder; run doppel-data split --out {folder}")
    if markers.read(folder, "split") is None and markers.read(folder, "hydrate") is None:
        raise UsageError(
            f"{folder}: split did not finish here (no done marker); run "
            f"doppel-data split --out {folder}"
        )


def read_sets(
    manifest_dir: str | Path, columns: list[str] | None = None, *, every: bool = False
) -> dict[str, pd.DataFrame]:
    """The sets of a manifest folder that split finished, in :data:`SETS` order: those present,
    or (``every``) all four, a missing one refused."""
    require_split(manifest_dir)
    folder = Path(manifest_dir)
    names = [s for s in SETS if every or (folder / f"{s}.parquet").is_file()]
    if not names:
        raise UsageError(
            f"{folder}: no manifest parquet files; run doppel-data split --out {folder}"
        )
    return {s: read_manifest(folder, s, columns) for s in names}


def require_images(manifest_dir: str | Path, sets: dict[str, pd.DataFrame]) -> None:
    """Refuse (one line, exit 2) a manifest one of whose images is gone from disk, naming the
    file and its scene: checked before a stage that reads images starts its work."""
    root = Path(manifest_dir) / "data"
    for name, df in sets.items():
        for side in ("a", "b"):
            for path in df[f"path_{side}"].unique():
                if not os.path.isfile(root / path):
                    _, scene, _ = parse_manifest_path(path)
                    raise UsageError(
                        f"{root / path}: missing, an image of scene {scene} in the {name} "
                        "set; crawl or mine the scene again, then split"
                    )


def set_counts(table: Any) -> dict[str, Any]:
    """What card.json says of a set (a pyarrow table of it): pairs, labels, scenes."""
    import pyarrow.compute as pc

    per_scene = pc.value_counts(table["scene"]).to_pylist()
    return {
        "pairs": len(table),
        "positives": pc.sum(pc.equal(table["label"], 1)).as_py() or 0,
        "negatives": pc.sum(pc.equal(table["label"], 0)).as_py() or 0,
        "scenes": len(per_scene),
        "per_scene": {
            r["values"]: r["counts"] for r in sorted(per_scene, key=lambda r: r["values"])
        },
    }


def rewrite_sets(
    folder: Path, sets: dict[str, pd.DataFrame], card: dict[str, Any], into: Path | None = None
) -> None:
    """The sets of a manifest folder a stage changed after split (remove, hydrate), the card
    with their counts, and croissant.json over the new files; written into ``into`` where
    they are staged to be swapped in together (:mod:`doppel_data.registry.swap`)."""
    into = into or folder
    import pyarrow as pa

    from doppel_data.publish import croissant
    from doppel_data.scene.files import write_json, write_table
    from doppel_data.version import __version__

    for name, df in sets.items():
        table = pa.Table.from_pandas(
            df[list(MANIFEST.names)], schema=MANIFEST, preserve_index=False
        )
        write_table(table, into / f"{name}.parquet")
        card.setdefault("counts", {})[name] = set_counts(table)
    write_json(into / "card.json", card)
    croissant.write_for_manifest(folder, sets, card, __version__, into=into)


def image_name(row_path: str, image_id: str) -> str:
    """A manifest photo's path inside an export's set folder, as the official layouts name
    it (and as an export's ``pairs_metadata/*.npy`` rows give it): <scene>/[flip_]images/<file>."""
    _, scene, local = parse_manifest_path(row_path)
    folder = "flip_images" if is_flip(image_id) else "images"
    return f"{scene}/{folder}/{Path(local).name}"
