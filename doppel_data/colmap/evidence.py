"""Where a verified pair's inliers fall, not only how many there are: the pair evidence that
mine-pairs writes as the last columns of ``pairs.parquet``.

Two photos of one surface match all over the part both see; two look-alike surfaces match only
on what is alike and leave the parts that differ unmatched, though both photos see them
(Heinly et al., ECCV 2014: conflicting observations). What both photos see is taken from the
pair's homography in COLMAP's database (``two_view_geometries.H``, estimated for every
verified pair): a keypoint of one image is in the overlap when the homography maps it inside
the other image. That is exact for a planar facade and a rough overlap elsewhere.

Per pair and image, on a :data:`GRID` x :data:`GRID` grid of the image:

- ``coverage``: of the cells holding a keypoint inside the overlap, the share holding an
  inlier (the smaller of the two images);
- ``conflict``: of the keypoints inside the overlap where the other image has texture too (one
  of its keypoints, mapped in, near: in the same or a neighbouring cell of a grid whose cells
  are :data:`NEAR` of the diagonal across), the share with no inlier near: what both photos
  see and do not match (the larger of the two images);
- ``overlap``: the share of the image's keypoints inside the overlap (the smaller).

Pairs without a usable homography get NaN: their judge falls back to the counts.
"""

from __future__ import annotations

import sqlite3
from collections import OrderedDict
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pandas as pd

from doppel_data.colmap.database import MAX_IMAGES
from doppel_data.progress import progress_bar

GRID = 12  # cells a side of the coverage grid
NEAR = 0.025  # the cell of the "near" grid, a share of the diagonal (near: within one cell,
# an area about that of a disc of 4% of the diagonal)
MIN_INLIERS = 8  # fewer inliers: no evidence (the pair does not verify anyway)
CACHE = 4096  # images whose keypoints stay in memory (pairs come sorted by first image)
COLUMNS = ("coverage", "conflict", "overlap")


def _mapped(points: np.ndarray, h: np.ndarray, width: int, height: int) -> np.ndarray:
    """Which points the homography maps in front of the camera and inside a width x height
    image."""
    w = points @ h[2, :2] + h[2, 2]
    ok = np.abs(w) > 1e-9
    x = np.where(ok, (points @ h[0, :2] + h[0, 2]) / np.where(ok, w, 1), -1)
    y = np.where(ok, (points @ h[1, :2] + h[1, 2]) / np.where(ok, w, 1), -1)
    inside: np.ndarray = ok & (w > 0) & (x >= 0) & (x < width) & (y >= 0) & (y < height)
    return inside


def _cells(points: np.ndarray, width: int, height: int) -> np.ndarray:
    cx = np.clip((points[:, 0] / max(width, 1) * GRID).astype(np.int64), 0, GRID - 1)
    cy = np.clip((points[:, 1] / max(height, 1) * GRID).astype(np.int64), 0, GRID - 1)
    cells: np.ndarray = cy * GRID + cx
    return cells


def _near(points: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """The cells of a grid with cells :data:`NEAR` of the diagonal across that are within one
    cell of one of ``points`` (a boolean grid, rows by columns): "near a point" without a
    search tree, in a few array operations."""
    step = NEAR * float(np.hypot(*size))
    shape = (int(size[1] // step) + 3, int(size[0] // step) + 3)  # one cell of margin a side
    grid = np.zeros(shape, bool)
    grid[_fine(points, step, shape)] = True
    near = grid.copy()
    near[1:] |= grid[:-1]
    near[:-1] |= grid[1:]
    spread = near.copy()
    spread[:, 1:] |= near[:, :-1]
    spread[:, :-1] |= near[:, 1:]
    return spread


def _fine(points: np.ndarray, step: float, shape: tuple[int, int]) -> tuple[np.ndarray, ...]:
    """Row and column of each point in a :func:`_near` grid (clipped to its margin)."""
    col = np.clip((points[:, 0] // step).astype(np.int64) + 1, 0, shape[1] - 1)
    row = np.clip((points[:, 1] // step).astype(np.int64) + 1, 0, shape[0] - 1)
    return row, col


def one_side(
    kp: np.ndarray,
    inliers: np.ndarray,
    other_kp: np.ndarray,
    to_other: np.ndarray,
    size: tuple[int, int],
    other_size: tuple[int, int],
) -> tuple[float, float, float]:
    """coverage, conflict and overlap of one image of a pair: its keypoints ``kp``, the
    indices of its inlier keypoints, the other image's keypoints, and the homography from
    this image to the other."""
    inside = _mapped(kp, to_other, *other_size)
    if not inside.any():
        return (np.nan, np.nan, np.nan)
    shown = kp[inside]
    cells = np.unique(_cells(shown, *size))
    matched = np.unique(_cells(kp[inliers], *size))
    coverage = float(np.isin(cells, matched, assume_unique=True).mean())
    from_other = np.linalg.inv(to_other)
    seen = _apply(other_kp[_mapped(other_kp, from_other, *size)], from_other)
    if not len(seen):
        return coverage, np.nan, float(inside.mean())
    texture = _near(seen, size)  # the other image has texture here
    step = NEAR * float(np.hypot(*size))
    at = _fine(shown, step, texture.shape)
    textured = texture[at]
    unmatched = ~_near(kp[inliers], size)[at][textured]
    conflict = float(unmatched.mean()) if textured.any() else np.nan
    return coverage, conflict, float(inside.mean())


def _apply(points: np.ndarray, h: np.ndarray) -> np.ndarray:
    homogeneous = np.c_[points, np.ones(len(points))] @ h.T
    mapped: np.ndarray = homogeneous[:, :2] / homogeneous[:, 2:3]
    return mapped


def pair_evidence(
    kp_a: np.ndarray,
    kp_b: np.ndarray,
    matches: np.ndarray,
    h: np.ndarray,
    size_a: tuple[int, int],
    size_b: tuple[int, int],
) -> tuple[float, float, float]:
    """(coverage, conflict, overlap) of a verified pair: keypoints (x, y) of both images, the
    inlier matches (index in a, index in b) and the homography from a to b."""
    if len(matches) < MIN_INLIERS or not np.isfinite(h).all() or abs(np.linalg.det(h)) < 1e-12:
        return (np.nan, np.nan, np.nan)
    w = kp_a[matches[:, 0]] @ h[2, :2] + h[2, 2]
    h = h if np.median(w) > 0 else -h  # a homography's scale, and so its sign, is free
    a = one_side(kp_a, matches[:, 0], kp_b, h, size_a, size_b)
    b = one_side(kp_b, matches[:, 1], kp_a, np.linalg.inv(h), size_b, size_a)
    if np.isnan(a[0]) or np.isnan(b[0]):
        return (np.nan, np.nan, np.nan)
    conflict = np.nan if np.isnan([a[1], b[1]]).all() else float(np.nanmax([a[1], b[1]]))
    return (min(a[0], b[0]), conflict, min(a[2], b[2]))


class _Keypoints:
    """Keypoints (x, y) of each image, read as asked and kept for the next pairs."""

    def __init__(self, con: sqlite3.Connection) -> None:
        self.con = con
        self.kept: OrderedDict[int, np.ndarray] = OrderedDict()

    def __getitem__(self, image_id: int) -> np.ndarray:
        if image_id in self.kept:
            self.kept.move_to_end(image_id)
            return self.kept[image_id]
        row = self.con.execute(
            "SELECT rows, cols, data FROM keypoints WHERE image_id = ?", (image_id,)
        ).fetchone()
        kp = np.zeros((0, 2))
        if row and row[0]:
            kp = np.frombuffer(row[2], np.float32).reshape(row[0], row[1])[:, :2].astype(float)
        self.kept[image_id] = kp
        if len(self.kept) > CACHE:
            self.kept.popitem(last=False)
        return kp


def _geometries(con: sqlite3.Connection, min_inliers: int) -> Iterator[tuple[int, bytes, bytes]]:
    query = (
        "SELECT pair_id, data, H FROM two_view_geometries WHERE rows >= ? AND H IS NOT NULL "
        "ORDER BY pair_id"
    )
    yield from con.execute(query, (min_inliers,))


def read(path: Path, min_inliers: int = MIN_INLIERS) -> pd.DataFrame:
    """The evidence of every pair of a COLMAP database with at least ``min_inliers`` inliers
    and a homography, in one pass over ``two_view_geometries`` (each image's keypoints read
    once while its pairs come): columns ``name_a``, ``name_b`` (in pair-id order) and
    :data:`COLUMNS`."""
    empty = pd.DataFrame({c: pd.Series(dtype=t) for c, t in _DTYPES.items()})
    if not path.is_file():
        return empty
    con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        names = dict(con.execute("SELECT image_id, name FROM images"))
        sizes = {
            iid: (w, h)
            for iid, w, h in con.execute(
                "SELECT image_id, width, height FROM images JOIN cameras USING (camera_id)"
            )
        }
        (total,) = con.execute(
            "SELECT COUNT(*) FROM two_view_geometries WHERE rows >= ?", (min_inliers,)
        ).fetchone()
        keypoints = _Keypoints(con)
        rows = []
        with progress_bar("pair evidence", total=total, unit="pairs") as advance:
            for pid, blob, h_blob in _geometries(con, min_inliers):
                ia, ib = divmod(int(pid), MAX_IMAGES)
                matches = np.frombuffer(blob, np.uint32).reshape(-1, 2).astype(np.int64)
                h = (
                    np.frombuffer(h_blob, np.float64).reshape(3, 3)
                    if h_blob
                    else np.full((3, 3), np.nan)
                )
                values = pair_evidence(
                    keypoints[ia], keypoints[ib], matches, h, sizes[ia], sizes[ib]
                )
                rows.append((names[ia], names[ib], *values))
                advance(1)
    finally:
        con.close()
    if not rows:
        return empty
    return pd.DataFrame(rows, columns=list(_DTYPES)).astype(_DTYPES)


def with_evidence(pairs: pd.DataFrame, path: Path, min_inliers: int = MIN_INLIERS) -> pd.DataFrame:
    """:meth:`doppel_data.colmap.database.Database.pairs` (names sorted in each row) with the
    evidence columns of the same database joined on: NaN for a pair it has none of (fewer
    than ``min_inliers`` inliers: the judge reads no evidence of a pair that did not verify,
    so none is computed)."""
    found = read(path, max(min_inliers, MIN_INLIERS))
    swap = (found["name_a"] > found["name_b"]).to_numpy()
    a, b = found["name_a"].to_numpy(), found["name_b"].to_numpy()
    found["name_a"], found["name_b"] = np.where(swap, b, a), np.where(swap, a, b)
    return pairs.merge(found, on=["name_a", "name_b"], how="left")


_DTYPES = {"name_a": object, "name_b": object, **{c: np.float64 for c in COLUMNS}}
