"""The card's estimate of wrong labels in each written set, from the mislabel filter's doubt
about each photo (``suspicious.parquet``'s ``doubt``): per set and per scene."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from doppel_data.labels import noise
from doppel_data.scene.files import read_checked
from doppel_data.scene.folder import Scene
from doppel_data.scene.schemas import SUSPICIOUS_WRITTEN
from doppel_data.stages.split.rows import source_ids


def _doubts(scenes_dir: Path, scene: str) -> dict[str, float]:
    """Image id -> doubt of one scene (empty: not judged by the evidence rule)."""
    path = Scene(scenes_dir / scene).suspicious
    if not path.is_file():
        return {}
    schema = pa.schema([SUSPICIOUS_WRITTEN.field("image_id")])
    table = read_checked(
        path, schema, hint="", columns=["image_id"], optional=("doubt",), arrow=True
    )
    if "doubt" not in table.schema.names:
        return {}
    doubt = table["doubt"].to_numpy(zero_copy_only=False).astype(float)
    ids = table["image_id"].to_pylist()
    return {i: d for i, d in zip(ids, doubt, strict=True) if np.isfinite(d)}


def _scene_estimate(table: pa.Table, doubts: dict[str, float]) -> dict[str, Any]:
    """A mirrored negative is right by construction (a mirror is never the same surface);
    every other pair is wrong when one of its photos is misfiled."""
    a = [doubts.get(i, np.nan) for i in source_ids(table["image_a"]).to_pylist()]
    b = [doubts.get(i, np.nan) for i in source_ids(table["image_b"]).to_pylist()]
    wrong = noise.expected_wrong(np.array(a, float), np.array(b, float))
    if "flipped" in table.schema.names:
        wrong = np.where(pc.is_valid(table["flipped"]).to_numpy(zero_copy_only=False), 0, wrong)
    return {"estimate": float(wrong.mean()) if len(wrong) else None, "pairs": len(wrong)}


def _by_scene(table: pa.Table) -> dict[str, np.ndarray]:
    """Scene -> its rows' indices, in order: one pass, not a filter of the set a scene."""
    if not len(table):
        return {}
    scenes = pc.dictionary_encode(table["scene"]).combine_chunks()
    codes = scenes.indices.to_numpy(zero_copy_only=False)
    order = np.argsort(codes, kind="stable")
    bounds = np.searchsorted(codes[order], np.arange(len(scenes.dictionary) + 1))
    names = scenes.dictionary.to_pylist()
    return {names[k]: order[bounds[k] : bounds[k + 1]] for k in range(len(names))}


def label_noise(tables: dict[str, pa.Table], scenes_dir: Path) -> dict[str, Any]:
    """Per set: the estimated share of wrong labels over its pairs from judged scenes, their
    count, and each such scene's own estimate (scenes without doubts are left out)."""
    cache: dict[str, dict[str, float]] = {}
    out: dict[str, Any] = {}
    for name, table in tables.items():
        per_scene: dict[str, Any] = {}
        total = pairs = 0.0
        for scene, rows in sorted(_by_scene(table).items()):
            doubts = cache.setdefault(scene, _doubts(scenes_dir, scene))
            if not doubts:
                continue
            found = per_scene[scene] = _scene_estimate(table.take(rows), doubts)
            total += (found["estimate"] or 0.0) * found["pairs"]
            pairs += found["pairs"]
        out[name] = {
            "estimate": total / pairs if pairs else None,
            "judged_pairs": int(pairs),
            "scenes": per_scene,
        }
    return out
