"""Stage 3a, ``doppel-data flip``: mirrored negatives from positive pairs (training only).

A mirrored photo of a facade shows a surface that does not exist, yet often still matches the
original's partner: a synthetic doppelganger. For each sampled verified positive pair, one
side (drawn with the seed and recorded) is mirrored into ``SCENE_DIR/flip/images/``, the new
pair is matched with the scene's COLMAP settings (in the scene's database) and written to
``SCENE_DIR/flip/pairs.parquet`` with ``source = "flip"``, ``flipped`` and ``label = 0``.
"""

from __future__ import annotations

import hashlib
import io
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
from PIL import Image, ImageOps

from doppel_data import schemas
from doppel_data.config import option
from doppel_data.errors import UsageError
from doppel_data.mine import colmap
from doppel_data.mine.stage import ColmapConfig, extract_missing, match_missing
from doppel_data.parquet_io import write_bytes_atomic, write_json, write_table
from doppel_data.sampling import sample, scene_rng

log = logging.getLogger(__name__)

FLIP_SUFFIX = ":flip"


@dataclass(kw_only=True)
class FlipConfig(ColmapConfig):
    """Which positives to mirror."""

    max_pairs: int = option(1000, help="Positive pairs mirrored per scene at most.")
    seed: int = option(0, help="Seed of the pair sample and of which side is mirrored.")


def mirror(scene_dir: Path, image: pd.Series) -> dict:
    """Write the mirrored copy of one image (once); its images.parquet row."""
    rel = f"flip/images/{Path(image['local_path']).stem}_flip.jpg"
    path = scene_dir / rel
    if not path.exists():
        with Image.open(scene_dir / image["local_path"]) as im:
            flipped = ImageOps.mirror(im.convert("RGB"))
        buf = io.BytesIO()
        flipped.save(buf, "JPEG", quality=95)
        write_bytes_atomic(path, buf.getvalue(), fsync=False)
    data = path.read_bytes()
    row = {k: image.get(k) for k in schemas.IMAGES.names}
    row.update(image_id=image["image_id"] + FLIP_SUFFIX, local_path=rel,
               sha1=hashlib.sha1(data).hexdigest(), size_bytes=len(data), mime="image/jpeg",
               title=f"mirrored: {image['title']}", status="ok", reason=None,
               direction_rule=f"mirror of {image['image_id']}")  # fmt: skip
    return row


def run(config: FlipConfig, scene_dirs: list[Path]) -> list[Path]:
    """Mirror and match every scene; returns the ``flip/pairs.parquet`` files."""
    return [run_scene(config, d) for d in scene_dirs]


def run_scene(config: FlipConfig, scene_dir: Path) -> Path:
    pairs_path = scene_dir / "pairs.parquet"
    if not pairs_path.exists():
        raise UsageError(f"{pairs_path} is missing: run `doppel-data mine-pairs {scene_dir}` first")
    pairs = pd.read_parquet(pairs_path)
    images = pd.read_parquet(scene_dir / "images.parquet")
    rng = scene_rng(config.seed, scene_dir.name)
    usable = pairs[(pairs["label"] == 1) & pairs["verified"] & ~pairs["suspicious"]]
    pos = sample(usable, config.max_pairs, rng)
    neg, path_of, n_mirrored = mirror_pairs(scene_dir, pos, images, rng)
    match_id_pairs(config, scene_dir, neg, path_of)
    out = flip_pairs(scene_dir.name, neg, scene_dir / "colmap" / "database.db", path_of,
                     config.min_inliers)  # fmt: skip
    out_dir = scene_dir / "flip"
    write_table(pa.Table.from_pandas(out, schema=schemas.FLIP_PAIRS, preserve_index=False),
                out_dir / "pairs.parquet")  # fmt: skip
    verified = int(out["verified"].sum())
    log.info("%s: mirrored %d/%d positives (%d images); %d/%d still verify (hard negatives)",
             scene_dir.name, len(out), int((pairs["label"] == 1).sum()), n_mirrored,
             verified, len(out))  # fmt: skip
    done = {"pairs": len(out), "verified": verified, "seed": config.seed}
    write_json(out_dir / "flip.done.json", {**done, "max_pairs": config.max_pairs})
    return out_dir / "pairs.parquet"


def mirror_pairs(
    scene_dir: Path, pairs: pd.DataFrame, images: pd.DataFrame, rng: np.random.Generator
) -> tuple[pd.DataFrame, dict[str, str], int]:
    """Mirror one side of each pair (drawn with ``rng``, recorded in ``flipped``), each image
    once, listed in ``flip/images.parquet``. Returns the mirrored pairs (ids ending in
    ``:flip``), image id -> path for originals and mirrors, and the number of mirrors."""
    images = images.drop_duplicates("image_id").set_index("image_id", drop=False)
    sides = rng.choice(["a", "b"], size=len(pairs))
    rows: dict[str, dict] = {}
    for source in (pairs[f"image_{side}"].iloc[k] for k, side in enumerate(sides)):
        if source not in rows:
            rows[source] = mirror(scene_dir, images.loc[source])
    mirrors = pd.DataFrame(list(rows.values()), columns=schemas.IMAGES.names)
    write_table(pa.Table.from_pandas(mirrors, schema=schemas.IMAGES, preserve_index=False),
                scene_dir / "flip" / "images.parquet")  # fmt: skip
    neg = pairs.copy()
    neg["flipped"] = sides
    neg["image_a"] = neg["image_a"] + np.where(sides == "a", FLIP_SUFFIX, "")
    neg["image_b"] = neg["image_b"] + np.where(sides == "b", FLIP_SUFFIX, "")
    path_of = dict(zip(images["image_id"], images["local_path"], strict=True))
    path_of.update(zip(mirrors["image_id"], mirrors["local_path"], strict=True))
    return neg, path_of, len(mirrors)


def match_id_pairs(
    config: ColmapConfig, scene_dir: Path, pairs: pd.DataFrame, path_of: dict[str, str]
) -> None:
    """Features for the images these pairs use, then matches, in the scene's database."""
    db = scene_dir / "colmap" / "database.db"
    pa_, pb_ = pairs["image_a"].map(path_of), pairs["image_b"].map(path_of)
    extract_missing(config, db, scene_dir, sorted(set(pa_) | set(pb_)))
    match_missing(config, db, [tuple(sorted(p)) for p in zip(pa_, pb_, strict=True)])


def with_counts(
    pairs: pd.DataFrame, db: Path, path_of: dict[str, str], min_inliers: int
) -> pd.DataFrame:
    """Keypoints, raw matches, inliers, geometry and ``verified`` of id pairs, from the
    database (a pair COLMAP found no match for gets zeros)."""
    raw = colmap.read_pairs(db).set_index(["name_a", "name_b"])
    n_kp = colmap.keypoint_counts(db)
    pa_, pb_ = pairs["image_a"].map(path_of), pairs["image_b"].map(path_of)
    found = raw.reindex([tuple(sorted(k)) for k in zip(pa_, pb_, strict=True)])
    out = pairs.copy()
    out["n_kp_a"], out["n_kp_b"] = pa_.map(n_kp).to_numpy(), pb_.map(n_kp).to_numpy()
    out["n_raw_matches"] = found["n_raw_matches"].fillna(0).to_numpy()
    out["n_inliers"] = found["n_inliers"].fillna(0).to_numpy()
    out["config"] = found["config"].fillna("UNDEFINED").to_numpy()
    out["verified"] = out["n_inliers"] >= min_inliers
    out["suspicious"] = False
    return out


def flip_pairs(
    scene: str, pos: pd.DataFrame, db: Path, path_of: dict[str, str], min_inliers: int
) -> pd.DataFrame:
    """The sampled pairs with the counts of their mirrored version."""
    cols = ["image_a", "image_b", "direction_a", "direction_b", "flipped"]
    out = with_counts(pos[cols], db, path_of, min_inliers)
    out["label"] = pd.array([0] * len(out), dtype="Int8")
    out["scene"], out["source"] = scene, "flip"
    return out[schemas.FLIP_PAIRS.names].reset_index(drop=True)
