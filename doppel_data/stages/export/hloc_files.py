"""``export --format hloc --matches colmap|lightglue|loftr``: the pairs as hloc's own files.

- ``images/<scene>/[flip_]images/<file>``: the photos (linked or copied), under the names the
  files use (hloc's ``image_dir`` is ``OUT/images``);
- ``pairs-<set>.txt`` (``name0 name1`` a line) and ``labels-<set>.csv``
  (``name0,name1,label,n_inliers``: hloc's files have no place for a label);
- ``features.h5``: per image, the keypoints its pairs' match files use (hloc's pixels: the
  original image's, COLMAP's minus 0.5), ``scores``, ``image_size``, and with ``colmap`` the
  SIFT ``descriptors`` (128 x N) of those keypoints from the scene's database;
- ``matches.h5``: per pair, ``matches0`` and ``matching_scores0`` (the match file's ``conf``:
  with ``colmap`` 1 for a match geometric verification kept, 0.5 for the others).

Keypoints are gathered from the match files (the matchers that find points per pair, LoFTR
among them, have no per-image list), so an image's keypoints are those of its pairs.
"""

from __future__ import annotations

import csv
import io
import logging
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from PIL import Image

from doppel_data.colmap import hloc
from doppel_data.colmap.database import Database
from doppel_data.errors import UsageError
from doppel_data.images.frame import frame_size
from doppel_data.progress import progress_bar
from doppel_data.publish.manifest import image_name
from doppel_data.scene.files import write_bytes_atomic
from doppel_data.scene.folder import parse_manifest_path
from doppel_data.stages.export import credits, official
from doppel_data.stages.export.common import Exported
from doppel_data.stages.export.config import ExportConfig

log = logging.getLogger(__name__)

IMAGES = "images"
ROUND = 1000  # keypoints closer than 1/1000 px are one keypoint


class Keypoints:
    """Each image's keypoints, gathered pair by pair: index of a point, and the arrays."""

    def __init__(self) -> None:
        self.points: dict[str, list[tuple[float, float]]] = {}
        self._index: dict[str, dict[tuple[int, int], int]] = {}

    def indices(self, name: str, points: np.ndarray) -> np.ndarray:
        """The index of each point; a point met twice in one pair (SIFT keeps two
        orientations at one place) gets a keypoint of its own the second time."""
        known = self._index.setdefault(name, {})
        listed = self.points.setdefault(name, [])
        out = np.empty(len(points), np.int64)
        used: set[int] = set()
        for k, (x, y) in enumerate(points.tolist()):
            key = (round(x * ROUND), round(y * ROUND))
            if key not in known or known[key] in used:
                known[key] = len(listed)
                listed.append((x, y))
            out[k] = known[key]
            used.add(out[k])
        return out


def _original(points: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Match-file coordinates (the official frame) back in the original's hloc pixels."""
    w, h = frame_size(*size)
    scale = np.array([w / size[0], h / size[1]], np.float64)
    return np.asarray(points, np.float64) / scale - hloc.COLMAP_SHIFT


def write(config: ExportConfig, manifests: dict[str, pd.DataFrame], out: Path) -> Exported:
    if config.matches is None:
        raise UsageError(
            "--format hloc needs --matches colmap, lightglue or loftr (the match files of "
            f"doppel-data matches {config.manifest_dir} --matcher ...)"
        )
    files = official.match_files(config, manifests)
    catalog, done = credits.Catalog(config.manifest_dir / "data"), Exported()
    sizes: dict[str, tuple[int, int]] = {}
    sources: dict[str, tuple[str, str]] = {}  # hloc name -> (manifest path, image id)
    for name, df in manifests.items():
        names = ([], [])  # type: tuple[list[str], list[str]]
        for side, col in enumerate(("a", "b")):
            for rel, image_id, src in zip(
                df[f"path_{col}"], df[f"image_{col}"], df[f"abs_path_{col}"], strict=True
            ):
                hname = image_name(rel, image_id)
                if hname not in sources:
                    official._place(Path(src), out / IMAGES / hname, config.copy)
                    done.credit(catalog, f"{IMAGES}/{hname}", rel, image_id)
                    with Image.open(src) as im:
                        sizes[hname] = im.size
                    sources[hname] = (rel, image_id)
                names[side].append(hname)
        done.files[name] = (
            [f"{IMAGES}/{n}" for n in names[0]],
            [f"{IMAGES}/{n}" for n in names[1]],
        )
        _pairs_files(out, name, df, names)
    if config.matches == "colmap":  # the database's own keypoints and match indices
        kps, pairs = _colmap(config.manifest_dir / "data", manifests, done, sources)
    else:
        kps = Keypoints()
        pairs = _matches(manifests, files, done, sizes, kps)
    _write_h5(config, out, pairs, kps, sizes, sources)
    return done


def _colmap(
    data: Path,
    manifests: dict[str, pd.DataFrame],
    done: Exported,
    sources: dict[str, tuple[str, str]],
) -> tuple[Keypoints, dict[tuple[str, str], tuple[np.ndarray, np.ndarray]]]:
    """Every keypoint of each image from its scene's database (SIFT lists keypoints at one
    place twice, with two orientations: kept apart), and each pair's raw matches, scored
    as the colmap match files score them."""
    kps, pairs = Keypoints(), {}
    for name in manifests:
        for a, b in zip(*done.files[name], strict=True):
            a, b = a.removeprefix(f"{IMAGES}/"), b.removeprefix(f"{IMAGES}/")
            if (a, b) in pairs:
                continue
            db, local_a = _database(data, sources[a][0])
            local_b = parse_manifest_path(sources[b][0])[2]
            for n, local in ((a, local_a), (b, local_b)):
                if n not in kps.points:
                    found = db.features(local)
                    points = found[0][:, :2] if found is not None else np.zeros((0, 2))
                    kps.points[n] = [tuple(p) for p in (points - hloc.COLMAP_SHIFT).tolist()]
            got = db.match_indices(local_a, local_b)
            if got is None:
                raise UsageError(
                    f"{sources[a][0]} / {sources[b][0]}: not matched in its scene's database "
                    "(an imported MegaScenes scene's natural pairs: use --matches lightglue or "
                    "loftr)"
                )
            m, verified = got
            pairs[(a, b)] = (m, np.where(verified, 1.0, 0.5).astype(np.float32))
    return kps, pairs


def _database(data: Path, rel: str) -> tuple[Database, str]:
    folder, scene, local = parse_manifest_path(rel)
    return Database(data / folder / scene / "colmap" / "database.db"), local


def _pairs_files(
    out: Path, name: str, df: pd.DataFrame, names: tuple[list[str], list[str]]
) -> None:
    lines = "".join(f"{a} {b}\n" for a, b in zip(*names, strict=True))
    write_bytes_atomic(out / f"pairs-{name}.txt", lines.encode())
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["name0", "name1", "label", "n_inliers"])
    for a, b, label, n in zip(*names, df["label"], df["n_inliers"], strict=True):
        writer.writerow([a, b, int(label), int(n)])
    write_bytes_atomic(out / f"labels-{name}.csv", buf.getvalue().encode())


def _matches(
    manifests: dict[str, pd.DataFrame],
    files: dict[str, str],
    done: Exported,
    sizes: dict[str, tuple[int, int]],
    kps: Keypoints,
) -> dict[tuple[str, str], tuple[np.ndarray, np.ndarray]]:
    """Each pair's matches as keypoint indices, and their scores."""
    out: dict[tuple[str, str], tuple[np.ndarray, np.ndarray]] = {}
    total = sum(len(df) for df in manifests.values())
    with progress_bar("hloc matches", total=total) as advance:
        for name, df in manifests.items():
            a_names, b_names = done.files[name]
            for pair_id, a, b in zip(df["pair_id"], a_names, b_names, strict=True):
                a, b = a.removeprefix(f"{IMAGES}/"), b.removeprefix(f"{IMAGES}/")
                if (a, b) not in out:
                    got = np.load(files[pair_id], allow_pickle=True).item()
                    ia = kps.indices(a, _original(got["kpt0"], sizes[a]))
                    ib = kps.indices(b, _original(got["kpt1"], sizes[b]))
                    conf = np.asarray(got["conf"], np.float32)
                    out[(a, b)] = (np.stack([ia, ib], -1), conf)
                advance(1)
    return out


def _descriptors(sources: dict[str, tuple[str, str]], root: Path, name: str, n: int) -> Any:
    """SIFT descriptors (128 x N) of an image's keypoints: its database's, in its order."""
    db, local = _database(root, sources[name][0])
    found = db.features(local)
    if found is None or len(found[1]) != n:
        return None
    return found[1].astype(np.float32).T


def _write_h5(
    config: ExportConfig,
    out: Path,
    pairs: dict[tuple[str, str], tuple[np.ndarray, np.ndarray]],
    kps: Keypoints,
    sizes: dict[str, tuple[int, int]],
    sources: dict[str, tuple[str, str]],
) -> None:
    data = config.manifest_dir / "data"
    with hloc.open_h5(out / "features.h5", "w") as h5:
        for name in sorted(sizes):
            points = np.array(kps.points.get(name, []), np.float32).reshape(-1, 2)
            sift = config.matches == "colmap"
            desc = _descriptors(sources, data, name, len(points)) if sift else None
            hloc.write_features(h5, name, points, sizes[name], descriptors=desc)
    with hloc.open_h5(out / "matches.h5", "w") as h5:
        for (a, b), (m, scores) in sorted(pairs.items()):
            hloc.write_matches(h5, a, b, m, scores, len(kps.points.get(a, [])))
    log.info(
        "hloc files: %s images, %s pairs (%s matches)",
        f"{len(sizes):,}",
        f"{len(pairs):,}",
        f"{sum(len(m) for m, _ in pairs.values()):,}",
    )
