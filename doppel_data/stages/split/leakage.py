"""Refuse manifests that leak: a test scene or a test photo seen in training.

A MegaScenes reconstruction feeding ``train_megadepth`` is refused when its scene is a test
landmark by name, MegaScenes id or category (:class:`TestLandmarks`), whatever its folder is
called; its photos then meet the test photos in the check below.

Commons files the same photo under several categories, often resized or recompressed, so
photos are compared by sha1 and by a 64-bit dHash (``--phash-threshold`` bits). A photo's
hash is the one its writer kept in images.parquet where it did (every source stage does
now); else it is made in worker processes (:mod:`.photo_hashes`) and kept by content in a
cache outside any dataset (:mod:`doppel_data.images.hash_cache`, ``--hash-cache``): never in
the scenes split only reads, and shared by every manifest folder made from them.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import pyarrow as pa
import pyarrow.compute as pc

from doppel_data.bucket.layout import category_key
from doppel_data.errors import UsageError
from doppel_data.executors import usable_cores
from doppel_data.images.hash_cache import HashCache
from doppel_data.publish.manifest import TEST, TRAIN_SETS
from doppel_data.scene import markers
from doppel_data.scene.folder import Scene
from doppel_data.stages.split.phash import close_pairs
from doppel_data.stages.split.photo_hashes import Photos, distinct, phashes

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
    tables: dict[str, pa.Table],
    config,
    roots: dict[str, Path | None],
    cache: Path | None,
    known: pa.Table | None = None,
) -> None:
    """Refuse (exit 2) a test scene in training, a test photo's file in training, or a
    training photo within ``--phash-threshold`` bits of a test photo's dHash (``known``: the
    hashes the scenes kept, :func:`.photo_hashes.written`)."""
    test = tables[TEST]
    train = pa.concat_tables([tables[s] for s in TRAIN_SETS])
    both = sorted(
        set(pc.unique(test["scene"]).to_pylist()) & set(pc.unique(train["scene"]).to_pylist())
    )
    if both:
        raise UsageError(f"test scene {both[0]} also appears in a training set")
    test_img, train_img = distinct(test), distinct(train)
    same = sorted(set(test_img.sha1) & set(train_img.sha1))
    if same:
        a = test_img.path[test_img.sha1.index(same[0])]
        b = train_img.path[train_img.sha1.index(same[0])]
        raise UsageError(f"the same file is in test ({a}) and train ({b}): sha1 {same[0]}")
    if not test_img.sha1 or not train_img.sha1:
        return
    both_img = Photos(test_img.sha1 + train_img.sha1, test_img.path + train_img.path)
    found = phashes(both_img, roots, HashCache(cache), usable_cores(), known)
    ta, tb = found[: len(test_img.sha1)], found[len(test_img.sha1) :]
    close = close_pairs(ta, tb, config.phash_threshold, threads=usable_cores())
    if close:
        i, j, d = close[0]
        raise UsageError(
            f"test image {test_img.path[i]} and train image {train_img.path[j]} "
            f"look like the same photo (dHash distance {d} <= --phash-threshold "
            f"{config.phash_threshold}); drop one of them or raise the threshold"
        )
    log.info(
        "no leakage: %s test and %s train images, no shared sha1, no dHash within %d bits",
        f"{len(test_img.sha1):,}",
        f"{len(train_img.sha1):,}",
        config.phash_threshold,
    )
