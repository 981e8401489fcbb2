"""Stage 3b, ``doppel-data megadepth``: MegaDepth positives by co-visibility and their mirrors.

Reads COLMAP models as MegaDepth v1 publishes them
(``MegaDepth_v1_SfM/<scene>/sparse/manhattan/<k>/`` beside ``<scene>/images``), D2-Net's
``Undistorted_SfM/<scene>/{images,sparse}``, or any model folder with an ``images`` folder
above it; or, with ``--megascenes``, a MegaScenes scene's published models
(:mod:`.megascenes`). Overlap of a pair is D2-Net's C[i,j]/C[i,i] from the image x 3D-point
incidence matrix (C = A·Aᵀ), the smaller of both directions
(:func:`doppel_data.colmap.models.overlaps`). Pairs with overlap in ``--overlap`` become
positives; one image of each is mirrored into its negative; both are matched with pycolmap
(:mod:`.pairs`).
"""

from __future__ import annotations

import hashlib
import logging
from pathlib import Path

import pandas as pd
import pyarrow as pa

from doppel_data import registry
from doppel_data.colmap.models import find_models, overlaps, read_tracks
from doppel_data.images.hashes import dhash_hex
from doppel_data.sampling import sample, scene_rng
from doppel_data.scene import schemas
from doppel_data.scene.files import write_table
from doppel_data.scene.folder import Scene
from doppel_data.stages.megadepth import megascenes, pairs
from doppel_data.stages.megadepth.config import MegaDepthConfig

log = logging.getLogger(__name__)


def run(
    config: MegaDepthConfig, out_dir: Path, *, parts: registry.Parts | None = None
) -> registry.Made:
    """Pairs of every scene under the MegaDepth folder into ``out_dir/<scene>`` (returns
    ``out_dir``), or of one MegaScenes scene into its folder (returns that folder). Each
    scene is marked as it finishes (``parts``, from the registry); a scene already marked
    with these settings is kept as it is, so a killed run's rerun does only the rest."""
    if config.megascenes is not None:
        return megascenes.run(config, out_dir / config.scene_name())
    assert config.folder is not None  # MegaDepthConfig.check
    by_scene: dict[str, list[tuple[Path, Path]]] = {}
    for scene, model, images in find_models(config.folder):
        by_scene.setdefault(scene, []).append((model, images))
    counts = {"scenes": 0, "kept": 0}
    for scene in sorted(by_scene):
        folder = out_dir / scene
        if scene in config.exclude:
            log.info("%s: excluded", scene)
            continue
        counts["scenes"] += 1
        if parts is not None and parts.current(folder):
            log.info("%s: done before with these settings, kept", scene)
            counts["kept"] += 1
            continue
        if parts is not None:
            parts.begin(folder)
        summary = run_scene(config, scene, by_scene[scene], folder)
        if parts is not None:
            parts.done(folder, summary)
    return registry.Made(out_dir, counts)


def run_scene(
    config: MegaDepthConfig, scene: str, models: list[tuple[Path, Path]], scene_dir: Path
) -> dict[str, int]:
    """One MegaDepth scene's pairs into ``scene_dir``; the counts its marker records."""
    frames = []
    for model, image_dir in models:
        ov = pairs.in_range(config, overlaps(read_tracks(model)))
        frames.append(ov.assign(image_dir=str(image_dir)))
    cand = pd.concat(frames, ignore_index=True).drop_duplicates(["name_a", "name_b"])
    rng = scene_rng(config.seed, "megadepth/" + scene)
    cand = sample(cand, config.max_pairs, rng, by=["name_a", "name_b"])
    images = _link_images(scene, cand, scene_dir)
    by_name = images.set_index("title")["image_id"]
    pos = pd.DataFrame(
        {
            "image_a": cand["name_a"].map(by_name).to_numpy(),
            "image_b": cand["name_b"].map(by_name).to_numpy(),
            "overlap": cand["overlap"].to_numpy(),
        }
    )
    return pairs.write_pairs(config, scene, pos, images, rng, scene_dir)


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
            local_bytes=src.stat().st_size,
            dhash=dhash_hex(src),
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
