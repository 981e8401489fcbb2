"""Stage 3b, ``doppel-data megadepth``: MegaDepth positives by co-visibility and their mirrors.

Reads COLMAP models as MegaDepth v1 publishes them
(``MegaDepth_v1_SfM/<scene>/sparse/manhattan/<k>/`` beside ``<scene>/images``), D2-Net's
``Undistorted_SfM/<scene>/{images,sparse}``, or any model folder with an ``images`` folder
above it. Overlap of a pair is D2-Net's C[i,j]/C[i,i] from the image x 3D-point incidence
matrix (C = A·Aᵀ), the smaller of both directions. Pairs with overlap in ``--overlap`` become
positives; one image of each is mirrored into its negative; both are matched with pycolmap.
"""

from __future__ import annotations

import hashlib
import logging
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pycolmap
import scipy.sparse as sp

from doppel_data import registry
from doppel_data.colmap.features import use_database
from doppel_data.colmap.mirror import match_id_pairs, mirror_pairs, with_counts
from doppel_data.errors import UsageError
from doppel_data.sampling import sample, scene_rng
from doppel_data.scene import schemas
from doppel_data.scene.files import write_table
from doppel_data.scene.folder import Scene
from doppel_data.stages.megadepth.config import MegaDepthConfig

log = logging.getLogger(__name__)


def find_models(root: Path) -> list[tuple[str, Path, Path]]:
    """(scene, model folder, image folder) for every COLMAP model under ``root``."""
    if not root.is_dir():
        raise UsageError(f"{root} is not a folder")
    found = []
    for images_bin in sorted(root.rglob("images.bin")):
        model = images_bin.parent
        up = model
        while up != root.parent and not (up / "images").is_dir():
            up = up.parent
        if (up / "images").is_dir():
            found.append((up.name, model, up / "images"))
    if not found:
        raise UsageError(f"{root}: no COLMAP model (images.bin) with an images folder above it")
    return found


def overlaps(rec: pycolmap.Reconstruction) -> pd.DataFrame:
    """Every co-visible pair of registered images: names and D2-Net overlap (min of both)."""
    ids = sorted(rec.images)
    row_of = {iid: k for k, iid in enumerate(ids)}
    rows, cols = [], []
    for col, point in enumerate(rec.points3D.values()):
        for el in point.track.elements:
            rows.append(row_of[el.image_id])
            cols.append(col)
    a = sp.csr_matrix(
        (np.ones(len(rows), np.float32), (rows, cols)), shape=(len(ids), max(1, len(rec.points3D)))
    )
    a.data[:] = 1  # an image sees a point once, however many observations
    c = (a @ a.T).tocoo()
    diag = np.asarray(a.sum(axis=1)).ravel()
    keep = c.row < c.col
    i, j, n = c.row[keep], c.col[keep], c.data[keep]
    score = np.minimum(n / diag[i], n / diag[j])
    names = np.array([rec.images[iid].name for iid in ids], dtype=object)
    return pd.DataFrame(
        {"name_a": names[i], "name_b": names[j], "shared": n.astype(np.int64), "overlap": score}
    )


def run(config: MegaDepthConfig, out_dir: Path) -> registry.Made:
    """Pairs of every scene under ``root`` into ``out_dir/<scene>``; returns ``out_dir``."""
    lo, hi = config.overlap
    if not 0 <= lo < hi <= 1:
        raise UsageError(f"--overlap {lo} {hi}: need 0 <= low < high <= 1")
    by_scene: dict[str, list[tuple[Path, Path]]] = {}
    for scene, model, images in find_models(config.root):
        by_scene.setdefault(scene, []).append((model, images))
    parts = {}
    for scene in sorted(by_scene):
        if scene in config.exclude:
            log.info("%s: excluded", scene)
            continue
        parts[out_dir / scene] = run_scene(config, scene, by_scene[scene], out_dir / scene)
    return registry.Made(out_dir, {"scenes": len(parts)}, parts=parts)  # each scene marked


def run_scene(
    config: MegaDepthConfig, scene: str, models: list[tuple[Path, Path]], scene_dir: Path
) -> dict[str, int]:
    """One scene's pairs into ``scene_dir``; the counts its marker records."""
    lo, hi = config.overlap
    folder = Scene(scene_dir)
    use_database(config, folder.database, owner=True)
    frames = []
    for model, image_dir in models:
        ov = overlaps(pycolmap.Reconstruction(model))
        ov["image_dir"] = str(image_dir)
        frames.append(ov[(ov["overlap"] >= lo) & (ov["overlap"] <= hi)])
    cand = pd.concat(frames, ignore_index=True).drop_duplicates(["name_a", "name_b"])
    rng = scene_rng(config.seed, "megadepth/" + scene)
    cand = sample(cand, config.max_pairs, rng, by=["name_a", "name_b"])
    images = _link_images(scene, cand, scene_dir)
    by_name = images.set_index("title")
    pos = pd.DataFrame(
        {
            "image_a": cand["name_a"].map(by_name["image_id"]).to_numpy(),
            "image_b": cand["name_b"].map(by_name["image_id"]).to_numpy(),
            "overlap": cand["overlap"].to_numpy(),
        }
    )
    neg, path_of, _ = mirror_pairs(folder, pos, images, rng)
    pos["flipped"] = None
    both = pd.concat([pos.assign(label=1), neg.assign(label=0)], ignore_index=True)
    match_id_pairs(config, folder, both, path_of)
    out = _with_counts(scene, both, folder.database, path_of, config.min_inliers)
    write_table(
        pa.Table.from_pandas(out, schema=schemas.MEGADEPTH_PAIRS, preserve_index=False),
        folder.pairs,
    )
    verified = out.groupby("label")["verified"].sum()
    log.info(
        "%s: %d positives (overlap %.2f-%.2f), %d mirrored negatives; verified %d and %d",
        scene,
        len(pos),
        lo,
        hi,
        len(neg),
        verified.get(1, 0),
        verified.get(0, 0),
    )
    return {"positives": len(pos), "negatives": len(neg)}


def _link_images(scene: str, cand: pd.DataFrame, scene_dir: Path) -> pd.DataFrame:
    """Link the images the pairs use into ``scene_dir/images``; their images.parquet rows."""
    rows = []
    names = pd.concat(
        [
            cand[["name_a", "image_dir"]].set_axis(["name", "dir"], axis=1),
            cand[["name_b", "image_dir"]].set_axis(["name", "dir"], axis=1),
        ]
    )
    for name, folder in sorted(set(zip(names["name"], names["dir"], strict=True))):
        src = Path(folder) / name
        rel = f"images/{name}"
        dst = scene_dir / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        if not (dst.exists() or dst.is_symlink()):
            dst.symlink_to(src.resolve())
        row = dict.fromkeys(schemas.IMAGES.names)
        row.update(
            scene=scene,
            image_id=f"megadepth:{scene}:{name}",
            title=name,
            local_path=rel,
            sha1=_sha1(src),
            status="ok",
            license="MegaDepth (see its terms)",
            url=str(src),
        )
        rows.append(row)
    images = pd.DataFrame(rows, columns=schemas.IMAGES.names)
    write_table(
        pa.Table.from_pandas(images, schema=schemas.IMAGES, preserve_index=False),
        Scene(scene_dir).images,
    )
    return images


def _sha1(path: Path) -> str:
    return hashlib.sha1(path.read_bytes()).hexdigest()


def _with_counts(
    scene: str, both: pd.DataFrame, db: Path, path_of: dict[str, str], min_inliers: int
) -> pd.DataFrame:
    out = with_counts(both, db, path_of, min_inliers)
    out["label"] = out["label"].astype("Int8")
    out["direction_a"] = out["direction_b"] = None
    out["scene"], out["source"] = scene, "megadepth"
    return out[schemas.MEGADEPTH_PAIRS.names].reset_index(drop=True)
