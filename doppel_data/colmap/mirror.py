"""Mirrored copies of images and the matching of id pairs: what flip and megadepth share.

A mirrored photo of a facade shows a surface that does not exist, yet often still matches the
original's partner: a synthetic doppelganger. Mirrors live in ``<scene>/flip/images/`` and
are listed, traced to their source, in ``<scene>/flip/images.parquet``.
"""

from __future__ import annotations

import hashlib
import io
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa

from doppel_data.colmap.database import Database
from doppel_data.colmap.features import extract_missing, match_missing
from doppel_data.colmap.options import ColmapConfig
from doppel_data.images.hashes import dhash_hex
from doppel_data.scene import schemas
from doppel_data.scene.files import write_bytes_atomic, write_table
from doppel_data.scene.folder import FLIP_SUFFIX, Scene, flip_id


def mirror(scene: Scene, image: pd.Series) -> dict[str, Any]:
    """Write the mirrored copy of one image (once); its images.parquet row."""
    from PIL import Image, ImageOps

    rel = (
        f"{scene.flip_images_dir.relative_to(scene.root)}/{Path(image['local_path']).stem}_flip.jpg"
    )
    path = scene.root / rel
    if not path.exists():
        with Image.open(scene.root / image["local_path"]) as im:
            flipped = ImageOps.mirror(im.convert("RGB"))
        buf = io.BytesIO()
        flipped.save(buf, "JPEG", quality=95)
        write_bytes_atomic(path, buf.getvalue(), fsync=False)
    data = path.read_bytes()
    row = {k: image.get(k) for k in schemas.IMAGES.names}
    row.update(
        image_id=flip_id(image["image_id"]),
        local_path=rel,
        sha1=hashlib.sha1(data).hexdigest(),
        size_bytes=len(data),
        local_bytes=len(data),
        dhash=dhash_hex(data),
        mime="image/jpeg",
        title=f"mirrored: {image['title']}",
        status="ok",
        reason=None,
        direction_rule=f"mirror of {image['image_id']}",
    )
    return row


def mirror_pairs(
    scene: Scene, pairs: pd.DataFrame, images: pd.DataFrame, rng: np.random.Generator
) -> tuple[pd.DataFrame, dict[str, str], int]:
    """Mirror one side of each pair (drawn with ``rng``, recorded in ``flipped``), each image
    once, listed in ``flip/images.parquet``. Returns the mirrored pairs (ids of mirrors),
    image id -> path for originals and mirrors, and the number of mirrors."""
    images = images.drop_duplicates("image_id").set_index("image_id", drop=False)
    sides = rng.choice(["a", "b"], size=len(pairs))
    rows: dict[str, dict[str, Any]] = {}
    for source in (pairs[f"image_{side}"].iloc[k] for k, side in enumerate(sides)):
        if source not in rows:
            rows[source] = mirror(scene, images.loc[source])
    mirrors = pd.DataFrame(list(rows.values()), columns=schemas.IMAGES.names)
    write_table(
        pa.Table.from_pandas(mirrors, schema=schemas.IMAGES, preserve_index=False),
        scene.flip_images,
    )
    neg = pairs.copy()
    neg["flipped"] = sides
    neg["image_a"] = neg["image_a"] + np.where(sides == "a", FLIP_SUFFIX, "")
    neg["image_b"] = neg["image_b"] + np.where(sides == "b", FLIP_SUFFIX, "")
    path_of = dict(zip(images["image_id"], images["local_path"], strict=True))
    path_of.update(zip(mirrors["image_id"], mirrors["local_path"], strict=True))
    return neg, path_of, len(mirrors)


def match_id_pairs(
    config: ColmapConfig, scene: Scene, pairs: pd.DataFrame, path_of: dict[str, str]
) -> None:
    """Features for the images these pairs use, then matches, in the scene's database."""
    pa_, pb_ = pairs["image_a"].map(path_of), pairs["image_b"].map(path_of)
    extract_missing(config, scene.database, scene.root, sorted(set(pa_) | set(pb_)))
    match_missing(config, scene.database, [tuple(sorted(p)) for p in zip(pa_, pb_, strict=True)])


def with_counts(
    pairs: pd.DataFrame, db: Path, path_of: dict[str, str], min_inliers: int
) -> pd.DataFrame:
    """Keypoints, raw matches, inliers, geometry and ``verified`` of id pairs, from the
    database (a pair COLMAP found no match for gets zeros)."""
    reader = Database(db)
    raw = reader.pairs().set_index(["name_a", "name_b"])
    n_kp = reader.keypoint_counts()
    pa_, pb_ = pairs["image_a"].map(path_of), pairs["image_b"].map(path_of)
    found = raw.reindex([tuple(sorted(k)) for k in zip(pa_, pb_, strict=True)])
    out = pairs.copy()
    out["n_kp_a"], out["n_kp_b"] = pa_.map(n_kp).to_numpy(), pb_.map(n_kp).to_numpy()
    out["n_raw_matches"] = found["n_raw_matches"].fillna(0).to_numpy()
    out["n_inliers"] = found["n_inliers"].fillna(0).to_numpy()
    out["config"] = found["config"].fillna("UNDEFINED").to_numpy()
    out["verified"] = out["n_inliers"] >= min_inliers
    return out
