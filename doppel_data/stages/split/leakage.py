"""Refuse manifests that leak: a test scene or a test photo seen in training.

A MegaScenes reconstruction feeding ``train_megadepth`` is refused when its scene is a test
landmark by name, MegaScenes id or category (:class:`TestLandmarks`), whatever its folder is
called; its photos then meet the test photos in the check below.

Commons files the same photo under several categories, often resized or recompressed, so
photos are compared by sha1 and by a 64-bit dHash (``--phash-threshold`` bits). Hashes are
cached by sha1 in the manifest folder split writes (and holds locked),
``<M>/.doppel/phash.parquet``: never in the scenes it only reads.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc

from doppel_data.bucket.layout import category_key
from doppel_data.errors import UsageError
from doppel_data.images.hashes import dhash
from doppel_data.progress import progress_bar
from doppel_data.publish.manifest import TEST, TRAIN_SETS
from doppel_data.scene import markers
from doppel_data.scene.files import write_table
from doppel_data.scene.folder import Scene, parse_manifest_path
from doppel_data.stages.split.phash import close_pairs

log = logging.getLogger(__name__)


@dataclass
class TestLandmarks:
    """What names a test landmark: its MegaScenes ids and its categories (as the bucket
    spells them), from the landmark list and from the test scenes' import markers."""

    ids: dict[int, str] = field(default_factory=dict)  # id -> the test scene it names
    categories: dict[str, str] = field(default_factory=dict)

    @classmethod
    def of(cls, rows: list[dict[str, str]], scenes: list[Scene]) -> TestLandmarks:
        found = cls()
        for row in rows:
            if row["split"] != "test":
                continue
            found.categories[category_key(row["category"])] = row["scene"]
            if row.get("megascenes_id"):
                found.ids[int(row["megascenes_id"])] = row["scene"]
        for scene in scenes:
            summary = (markers.read(scene.root, "megascenes") or {}).get("summary") or {}
            if isinstance(summary.get("scene_id"), int):
                found.ids[summary["scene_id"]] = scene.name
            if isinstance(summary.get("category"), str):
                found.categories[category_key(summary["category"])] = scene.name
        return found

    def refuse(self, scene: Scene, landmarks: Path | None) -> None:
        """One line when a MegaDepth scene made from MegaScenes is a test landmark."""
        summary = (markers.read(scene.root, "megadepth") or {}).get("summary") or {}
        scene_id, category = summary.get("scene_id"), summary.get("category")
        test = self.ids.get(scene_id) if isinstance(scene_id, int) else None
        if test is None and isinstance(category, str):
            test = self.categories.get(category_key(category))
        if test is not None:
            raise UsageError(
                f"MegaDepth scene {scene.name} is MegaScenes scene {scene_id} ({category}), "
                f"the test landmark {test} of {landmarks}: it cannot feed train_megadepth"
            )


def check(tables: dict[str, pa.Table], config, roots: dict[str, Path | None], cache: Path) -> None:
    test = tables[TEST]
    train = pa.concat_tables([tables[s] for s in TRAIN_SETS])
    both = sorted(
        set(pc.unique(test["scene"]).to_pylist()) & set(pc.unique(train["scene"]).to_pylist())
    )
    if both:
        raise UsageError(f"test scene {both[0]} also appears in a training set")
    test_img, train_img = _images(test), _images(train)
    same = sorted(set(test_img["sha1"]) & set(train_img["sha1"]))
    if same:
        a = test_img[test_img["sha1"] == same[0]].iloc[0]
        b = train_img[train_img["sha1"] == same[0]].iloc[0]
        raise UsageError(
            f"the same file is in test ({a['path']}) and train ({b['path']}): sha1 {same[0]}"
        )
    if test_img.empty or train_img.empty:
        return
    hashes = phashes(pd.concat([test_img, train_img]), roots, cache)
    ta, tb = test_img["sha1"].map(hashes).to_numpy(), train_img["sha1"].map(hashes).to_numpy()
    close = close_pairs(ta, tb, config.phash_threshold)
    if close:
        i, j, d = close[0]
        raise UsageError(
            f"test image {test_img['path'].iloc[i]} and train image {train_img['path'].iloc[j]} "
            f"look like the same photo (dHash distance {d} <= --phash-threshold "
            f"{config.phash_threshold}); drop one of them or raise the threshold"
        )
    log.info(
        "no leakage: %s test and %s train images, no shared sha1, no dHash within %d bits",
        f"{len(test_img):,}",
        f"{len(train_img):,}",
        config.phash_threshold,
    )


def _images(pairs: pa.Table) -> pd.DataFrame:
    """Each distinct photo of the pairs (by sha1) with the first path it has there."""
    sha1 = pa.concat_arrays(pairs["sha1_a"].chunks + pairs["sha1_b"].chunks)
    path = pa.chunked_array(pairs["path_a"].chunks + pairs["path_b"].chunks, pa.string())
    # codes are numbered in order of first appearance: a row is a first one when its code
    # exceeds every code before it
    codes = pc.dictionary_encode(sha1, null_encoding="encode").indices
    index = codes.to_numpy(zero_copy_only=False).astype(np.int64)
    before = np.maximum.accumulate(np.concatenate([[-1], index[:-1]]))
    first = np.flatnonzero(index > before)
    return pd.DataFrame(
        {"sha1": sha1.take(first).to_pylist(), "path": path.take(first).to_pylist()}
    )


def phashes(
    images: pd.DataFrame, roots: dict[str, Path | None], cache_path: Path
) -> dict[str, np.uint64]:
    """sha1 -> dHash, from the cache or the files (paths start with their root's name)."""
    cache = {}
    if cache_path.is_file():
        try:
            df = pd.read_parquet(cache_path)
        except (pa.ArrowException, OSError, ValueError):
            df = pd.DataFrame({"sha1": [], "dhash": []})  # a cache: rebuilt when unreadable
        cache = dict(zip(df["sha1"], df["dhash"].astype(np.uint64), strict=True))
    todo = images[[s not in cache for s in images["sha1"]]].drop_duplicates("sha1")
    with progress_bar("hashing images", total=len(todo)) as advance:
        for sha1, path in zip(todo["sha1"], todo["path"], strict=True):
            root, scene, local = parse_manifest_path(path)
            base = roots[root]
            assert base is not None  # parse_manifest_path only names roots the split has
            file = base / scene / local
            try:
                cache[sha1] = np.uint64(dhash(file))
            except (OSError, ValueError) as e:
                todo_msg = f"fix or remove it and mine {base / scene} again"
                raise UsageError(
                    f"{file}: can't be decoded for the leakage check ({e}); {todo_msg}"
                ) from None
            advance(1)
    if len(todo):
        table = pa.table({"sha1": list(cache), "dhash": np.array(list(cache.values()), np.uint64)})
        write_table(table, cache_path)
        log.info("hashed %d images (cache: %s)", len(todo), cache_path)
    return cache
