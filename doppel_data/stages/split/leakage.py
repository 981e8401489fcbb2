"""Refuse manifests that leak: a test scene or a test photo seen in training.

A MegaScenes reconstruction feeding ``train_megadepth`` is refused when its scene is a test
landmark by name, MegaScenes id or category (:class:`TestLandmarks`), whatever its folder is
called; its photos then meet the test photos in the check below.

Commons files the same photo under several categories, often resized or recompressed, so
photos are compared by sha1 and by a 64-bit dHash (``--phash-threshold`` bits). Hashes are
made in threads and kept by sha1 in a cache outside any dataset
(:mod:`doppel_data.images.hash_cache`, ``--hash-cache``): never in the scenes split only
reads, and shared by every manifest folder made from them.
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
from doppel_data.executors import usable_cores
from doppel_data.images import hash_cache
from doppel_data.images.hash_cache import HashCache
from doppel_data.images.hashes import dhash_files
from doppel_data.progress import progress_bar
from doppel_data.publish.manifest import TEST, TRAIN_SETS
from doppel_data.scene import markers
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


def check(
    tables: dict[str, pa.Table], config, roots: dict[str, Path | None], cache: Path | None
) -> None:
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
    hashes = phashes(pd.concat([test_img, train_img]), roots, HashCache(cache))
    ta, tb = hashes[: len(test_img)], hashes[len(test_img) :]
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


def phashes(images: pd.DataFrame, roots: dict[str, Path | None], cache: HashCache) -> np.ndarray:
    """The dHash of each row's photo (paths start with their root's name), from the cache
    where it has the photo as it is now, else from the file (the cache keeps what was
    hashed)."""
    files = _files(images["path"].tolist(), roots)
    try:
        keys = hash_cache.keys(images["sha1"].tolist(), files)
    except OSError as e:
        raise UsageError(
            f"{e.filename}: can't be read for the leakage check ({e.strerror})"
        ) from None
    hashes, known = cache.lookup(keys)
    todo = np.flatnonzero(~known)
    with progress_bar("hashing images", total=len(todo)) as advance:
        made = dhash_files([Path(files[i]) for i in todo], usable_cores(), advance)
    for i, value in zip(todo, made, strict=True):
        if isinstance(value, ValueError):
            root, scene, _ = parse_manifest_path(images["path"].iloc[i])
            raise UsageError(
                f"{files[i]}: can't be decoded for the leakage check ({value}); "
                f"fix or remove it and mine {roots[root]}/{scene} again"
            )
    if len(todo):
        hashes[todo] = np.array(made, np.uint64)
        cache.add([keys[i] for i in todo], hashes[todo])
        cache.save()
    log.info("dHash of %s images: %s from the cache", f"{len(keys):,}", f"{known.sum():,}")
    return hashes


def _files(paths: list[str], roots: dict[str, Path | None]) -> list[str]:
    """Each manifest path's file. The first path of each scene is checked in full
    (:func:`parse_manifest_path`), the rest for the parts that could leave the scene."""
    bases = {name: str(root) for name, root in roots.items() if root is not None}
    seen: set[tuple[str, str]] = set()
    out = []
    for path in paths:
        parts = path.split("/")
        if len(parts) < 3 or (parts[0], parts[1]) not in seen or not _plain(parts[2:], path):
            root, scene, _ = parse_manifest_path(path)  # a bad one raises
            seen.add((root, scene))
        out.append(f"{bases[parts[0]]}/{path[len(parts[0]) + 1 :]}")
    return out


def _plain(parts: list[str], path: str) -> bool:
    return "\\" not in path and not any(p in ("", ".", "..") for p in parts)
