"""The COLMAP matcher: a scene's own SIFT matches, in the official frame, no weights.

A MegaScenes scene's natural pairs are read from its published database
(``colmap/megascenes.db``, through the names ``megascenes`` recorded), its flips from the
database flip filled.

Every raw match of the pair in the scene's database is written; ``conf`` is 1.0 for the ones
geometric verification kept and 0.5 for the others, so that the official loader's threshold
(conf > 0.8) and its fundamental-matrix RANSAC see exactly what COLMAP verified.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from PIL import Image

from doppel_data.colmap.database import Database
from doppel_data.config import digest
from doppel_data.images.frame import to_frame
from doppel_data.scene.folder import Scene
from doppel_data.stages.matches.base import scene_file
from doppel_data.stages.matches.config import MatchesConfig

VERIFIED, RAW = 1.0, 0.5


def fingerprint(database: Path) -> str:
    """What decides the matches: the settings stamp of the scene's database."""
    return digest({"matcher": "colmap", "stamp": Database(database).stamp()})


def match(
    database: Path, scene_dir: Path, name_a: str, name_b: str, names: dict[str, str] | None = None
) -> dict[str, np.ndarray]:
    """The pair's matches (empty arrays when it was never matched); ``names`` maps a local
    path to its name in the database where they differ (a MegaScenes database)."""
    names = names or {}
    found = Database(database).match_points(names.get(name_a, name_a), names.get(name_b, name_b))
    if found is None:
        empty = np.zeros((0, 2), np.float32)
        return {"kpt0": empty, "kpt1": empty, "conf": np.zeros(0, np.float32)}
    pa, pb, verified = found
    with Image.open(scene_dir / name_a) as ia, Image.open(scene_dir / name_b) as ib:
        (wa, ha), (wb, hb) = ia.size, ib.size
    conf = np.where(verified, VERIFIED, RAW).astype(np.float32)
    return {"kpt0": to_frame(pa, wa, ha), "kpt1": to_frame(pb, wb, hb), "conf": conf}


class ColmapMatcher:
    name = "colmap"
    batch = 1

    def __init__(self, config: MatchesConfig) -> None:
        self.manifest_dir = config.manifest_dir
        self._stamps: dict[Path, str] = {}
        self._names: dict[Path, dict[str, str]] = {}

    def fingerprint(self, path_a: str) -> str:
        folder = Scene(scene_file(self.manifest_dir, path_a)[0])
        if folder.root not in self._stamps:
            imported = folder.megascenes_names
            extra = imported.stat().st_mtime_ns if imported.is_file() else None
            self._stamps[folder.root] = digest([fingerprint(folder.database), extra])
        return self._stamps[folder.root]

    def match(self, rows: pd.DataFrame) -> list[dict[str, np.ndarray]]:
        out = []
        for a, b in zip(rows["path_a"], rows["path_b"], strict=True):
            (scene, name_a), (_, name_b) = (
                scene_file(self.manifest_dir, a),
                scene_file(self.manifest_dir, b),
            )
            names = self._imported(Scene(scene))
            if names and name_a in names and name_b in names:  # a pair of the published DB
                db = Scene(scene).megascenes_database
                out.append(match(db, scene, name_a, name_b, names))
            else:
                out.append(match(Scene(scene).database, scene, name_a, name_b))
        return out

    def _imported(self, scene: Scene) -> dict[str, str]:
        """Local path -> database name of an imported MegaScenes scene ({} otherwise)."""
        if scene.root not in self._names:
            path = scene.megascenes_names
            table = pd.read_parquet(path) if path.is_file() else None
            self._names[scene.root] = (
                dict(zip(table["local_path"], table["name"], strict=True))
                if table is not None
                else {}
            )
        return self._names[scene.root]
