"""``adopt --from-hloc DIR``: pairs matched with hloc, verified here into ``pairs.parquet``.

DIR holds one pairs file (``*.txt``), one features file and one matches file (``*.h5``:
``features.h5``/``matches.h5``, or hloc's own names such as ``feats-superpoint-n4096-r1024.h5``
and ``feats-superpoint-n4096-r1024_matches-superglue_pairs-netvlad.h5``). Image names are
the scene's ``local_path``s (hloc given the scene folder) or those without ``images/``
(hloc given ``SCENE/images/``). Each pair's matches are verified by COLMAP's own pipeline
(``pycolmap.verify_matches``, under the options and RANSAC seed mine-pairs verifies with) on a
scratch database of the scene's images, as hloc's own reconstruction does.
"""

from __future__ import annotations

import logging
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from doppel_data.colmap import hloc, options
from doppel_data.colmap.database import Database
from doppel_data.errors import UsageError
from doppel_data.labels.pairs import label_pairs
from doppel_data.progress import progress_bar
from doppel_data.scene import schemas
from doppel_data.scene.files import write_frame
from doppel_data.scene.folder import Scene

log = logging.getLogger(__name__)


def _files(folder: Path) -> tuple[Path, Path, Path]:
    """(pairs file, features file, matches file) of an hloc output folder."""
    if not folder.is_dir():
        raise UsageError(f"--from-hloc {folder}: no such folder")
    pairs = sorted(folder.glob("*.txt"))
    h5 = sorted(folder.glob("*.h5"))
    matches = [p for p in h5 if "match" in p.name]
    features = [p for p in h5 if p not in matches]
    for found, what in (
        (pairs, "pairs .txt"),
        (features, "features .h5"),
        (matches, "matches .h5"),
    ):
        if len(found) != 1:
            raise UsageError(
                f"--from-hloc {folder}: {len(found)} {what} files; one is needed "
                "(features.h5 and matches.h5 name themselves)"
            )
    return pairs[0], features[0], matches[0]


def _local(name: str, known: set[str]) -> str | None:
    for candidate in (name, f"images/{name}"):
        if candidate in known:
            return candidate
    return None


def _verify(
    scene: Scene, pairs: list[tuple[str, str]], feats: Any, found: Any, local: dict[str, str]
) -> pd.DataFrame:
    """Raw matches, inliers and configuration of each pair, from COLMAP's own verification
    (``pycolmap.verify_matches``, as mine-pairs' matching runs it) on a database of the
    scene's images (cameras as COLMAP's reader makes them) with hloc's keypoints and
    matches: a scratch database, removed afterwards."""
    import pycolmap

    names = sorted({local[n] for pair in pairs for n in pair})
    with tempfile.TemporaryDirectory() as tmp:
        db_path, pair_file = Path(tmp) / "hloc.db", Path(tmp) / "pairs.txt"
        options.quiet()
        pycolmap.Database.open(db_path).close()  # COLMAP's schema, empty
        pycolmap.import_images(
            db_path, scene.root, camera_mode=pycolmap.CameraMode.PER_IMAGE, image_names=names
        )
        db = pycolmap.Database.open(db_path)
        ids = {im.name: im.image_id for im in db.read_all_images()}
        hloc_name = {local[n]: n for pair in pairs for n in pair}
        for name in names:
            kp = hloc.keypoints(feats, hloc_name[name])
            if kp is None:
                raise UsageError(f"features file: no keypoints for {hloc_name[name]}")
            db.write_keypoints(ids[name], (kp + hloc.COLMAP_SHIFT).astype(np.float32))
        with progress_bar("reading hloc matches", total=len(pairs)) as advance:
            for a, b in pairs:
                got = hloc.matches(found, a, b)
                if got is None:
                    raise UsageError(f"matches file: no matches group for the pair {a} {b}")
                db.write_matches(ids[local[a]], ids[local[b]], got[0].astype(np.uint32))
                advance(1)
        db.close()
        pair_file.write_text("".join(f"{local[a]} {local[b]}\n" for a, b in pairs))
        pycolmap.verify_matches(db_path, pair_file, options.verification_options())
        return Database(db_path).pairs()


def write_pairs(scene: Scene, folder: Path, min_inliers: int) -> int:
    """pairs.parquet from hloc's files; returns the number of pairs."""
    pairs_file, features, matches = _files(folder)
    images = scene.read_images()
    images = images[images["status"] == "ok"].drop_duplicates("local_path")
    known = set(images["local_path"])
    listed = hloc.read_pairs(pairs_file)
    local = {n: _local(n, known) for pair in listed for n in pair}
    unknown = sorted(n for n, p in local.items() if p is None)
    if unknown:
        raise UsageError(
            f"{pairs_file}: {len(unknown)} names match no image of {scene.root}, such as "
            f"{unknown[0]!r} (names are local paths, images/x.jpg, or x.jpg)"
        )
    by_path = images.set_index("local_path")
    with hloc.open_h5(features) as feats, hloc.open_h5(matches) as found:
        raw = _verify(scene, listed, feats, found, {n: p for n, p in local.items() if p})
    pairs = label_pairs(scene.name, raw, by_path["image_id"], by_path["direction"], min_inliers)
    write_frame(pairs, schemas.PAIRS, scene.pairs)
    log.info(
        "%s: %s hloc pairs verified here, %s with at least %d inliers",
        scene.name,
        f"{len(pairs):,}",
        f"{int(pairs['verified'].sum()):,}",
        min_inliers,
    )
    return len(pairs)
