"""The COLMAP matcher: a scene's own SIFT matches, in the official frame, no weights.

Every raw match of the pair in the scene's database is written; ``conf`` is 1.0 for the ones
geometric verification kept and 0.5 for the others, so that the official loader's threshold
(conf > 0.8) and its fundamental-matrix RANSAC see exactly what COLMAP verified.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

from doppel_data.colmap.database import Database
from doppel_data.config import digest
from doppel_data.matches.frame import to_frame

VERIFIED, RAW = 1.0, 0.5


def fingerprint(database: Path) -> str:
    """What decides the matches: the settings stamp of the scene's database."""
    return digest({"matcher": "colmap", "stamp": Database(database).stamp()})


def match(database: Path, scene_dir: Path, name_a: str, name_b: str) -> dict[str, np.ndarray]:
    """The pair's matches (empty arrays when it was never matched)."""
    found = Database(database).match_points(name_a, name_b)
    if found is None:
        empty = np.zeros((0, 2), np.float32)
        return {"kpt0": empty, "kpt1": empty, "conf": np.zeros(0, np.float32)}
    pa, pb, verified = found
    with Image.open(scene_dir / name_a) as ia, Image.open(scene_dir / name_b) as ib:
        (wa, ha), (wb, hb) = ia.size, ib.size
    conf = np.where(verified, VERIFIED, RAW).astype(np.float32)
    return {"kpt0": to_frame(pa, wa, ha), "kpt1": to_frame(pb, wb, hb), "conf": conf}
