"""Pairs labelled by where two cameras stood and looked: the rule of ``geo-pairs``.

Each camera is a position, a heading (degrees clockwise from north) and a horizontal field
of view; what it sees of the ground plane is its view cone, a circular sector of radius
``depth`` around the heading. Two cameras are

- a **positive** candidate when they stand within ``max_distance`` of each other, their
  headings differ by at most ``max_turn`` and their cones overlap by at least
  ``min_overlap`` of the smaller cone's area: they look at the same surface;
- a **negative** candidate when they stand within ``near`` of each other and their headings
  differ by at least ``opposite``: back to back, or facing each other across a street, each
  sees a surface the other cannot;
- nothing otherwise.

``max_turn < opposite`` (checked), so no pair is both. The verdict depends on the two cameras
alone, in either order, and not on where north is (rotating the whole scene, positions and
headings, changes nothing): it is a function of the distance, the relative bearing and the
cones. Candidates of a whole collection are found with a k-d tree on local metres, so the
search is O(n log n), never all pairs (:func:`candidate_pairs`).

The cones' overlap is measured on a fixed pattern of points spread evenly over each cone's
area (``SAMPLES`` of them): the share of one cone's points inside the other, both ways, made
into the shared area and divided by the smaller cone's. It is exact to about 1%, and the same
pattern is used everywhere, so one pair always gets one verdict.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from doppel_data.progress import progress_bar

EARTH_RADIUS = 6_371_008.8  # metres, the mean radius
RINGS, SPOKES = 12, 24  # the sample pattern of a cone: rings of equal area, spokes
SAMPLES = RINGS * SPOKES
FULL_FRAME_DIAGONAL = math.hypot(36.0, 24.0)  # mm: what "35 mm equivalent" is equal in
CHUNK = 20_000  # pairs measured at once: arrays of SAMPLES x CHUNK floats, 46 MB each


@dataclass(frozen=True, kw_only=True)
class PoseRule:
    """The rule's parameters (``geo-pairs``' options), recorded in its marker."""

    max_distance: float = 30.0
    max_turn: float = 45.0
    min_overlap: float = 0.3
    depth: float = 60.0
    near: float = 30.0
    opposite: float = 160.0

    def __post_init__(self) -> None:
        if not self.max_turn < self.opposite:
            raise ValueError(
                f"max_turn {self.max_turn} must be below opposite {self.opposite}: a pair "
                "would be a positive and a negative at once"
            )

    @property
    def radius(self) -> float:
        """How far apart two cameras of any candidate stand at most."""
        return max(self.max_distance, self.near)


def turn(a: Any, b: Any) -> np.ndarray:
    """The angle between two headings (numbers or arrays), 0 to 180 degrees."""
    d = np.abs((np.asarray(a, float) - np.asarray(b, float)) % 360.0)
    out: np.ndarray = np.minimum(d, 360.0 - d)
    return out


def local_metres(lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
    """(east, north) metres around the collection's middle: an equirectangular projection,
    within 0.1% over tens of kilometres, which is all the rule needs."""
    lat, lon = np.asarray(lat, float), np.asarray(lon, float)
    lat0 = float(np.mean(lat)) if len(lat) else 0.0
    lon0 = float(np.angle(np.mean(np.exp(1j * np.radians(lon))), deg=True)) if len(lon) else 0.0
    dlon = (lon - lon0 + 180.0) % 360.0 - 180.0
    x = np.radians(dlon) * EARTH_RADIUS * math.cos(math.radians(lat0))
    y = np.radians(lat - lat0) * EARTH_RADIUS
    return np.stack([x, y], axis=1)


def _pattern() -> tuple[np.ndarray, np.ndarray]:
    """The unit cone's sample points: (radius share, angle share in -1/2..1/2), each standing
    for an equal area."""
    r = np.sqrt((np.arange(RINGS) + 0.5) / RINGS)
    a = (np.arange(SPOKES) + 0.5) / SPOKES - 0.5
    rr, aa = np.meshgrid(r, a, indexing="ij")
    return rr.ravel(), aa.ravel()


PATTERN = _pattern()


def _inside_share(
    apex: np.ndarray,
    heading: np.ndarray,
    fov: np.ndarray,
    other: np.ndarray,
    other_heading: np.ndarray,
    other_fov: np.ndarray,
    depth: float,
) -> np.ndarray:
    """The share of each first cone's sample points that lie inside the second cone: within
    ``depth`` of its apex, and at most half its angle off its heading (a cosine compared)."""
    r, a = PATTERN
    spoke = np.radians(heading[:, None] + a[None, :SPOKES] * fov[:, None])  # pairs x spokes
    reach = r[::SPOKES] * depth  # the rings' radii
    ring = reach[None, :, None]
    px = (apex[:, 0] - other[:, 0])[:, None, None] + ring * np.sin(spoke)[:, None, :]
    py = (apex[:, 1] - other[:, 1])[:, None, None] + ring * np.cos(spoke)[:, None, :]
    hx = np.sin(np.radians(other_heading))[:, None, None]
    hy = np.cos(np.radians(other_heading))[:, None, None]
    half = np.cos(np.radians(other_fov / 2.0))[:, None, None]
    far = np.hypot(px, py)
    inside = (far <= depth) & (px * hx + py * hy >= half * far)
    share: np.ndarray = inside.reshape(len(apex), -1).mean(axis=1)
    return share


def cone_overlap(
    xy_a: np.ndarray,
    heading_a: np.ndarray,
    fov_a: np.ndarray,
    xy_b: np.ndarray,
    heading_b: np.ndarray,
    fov_b: np.ndarray,
    depth: float,
) -> np.ndarray:
    """The shared area of each pair's cones over the smaller cone's area (0 to 1); the same
    whichever camera comes first."""
    xy_a, xy_b = np.atleast_2d(xy_a), np.atleast_2d(xy_b)
    heading_a, heading_b = np.atleast_1d(heading_a), np.atleast_1d(heading_b)
    fov_a, fov_b = np.atleast_1d(fov_a).astype(float), np.atleast_1d(fov_b).astype(float)
    out = np.empty(len(xy_a))
    total = len(xy_a) if len(xy_a) > CHUNK else 0  # a bar only where it takes a while
    with progress_bar("cone overlaps", total=total, unit="pairs") as advance:
        for at in range(0, len(xy_a), CHUNK):
            s = slice(at, at + CHUNK)
            ab = _inside_share(
                xy_a[s], heading_a[s], fov_a[s], xy_b[s], heading_b[s], fov_b[s], depth
            )
            ba = _inside_share(
                xy_b[s], heading_b[s], fov_b[s], xy_a[s], heading_a[s], fov_a[s], depth
            )
            area_a, area_b = fov_a[s], fov_b[s]  # a sector's area is proportional to its angle
            out[s] = (ab * area_a + ba * area_b) / 2.0 / np.minimum(area_a, area_b)
            advance(len(ab))
    return np.clip(out, 0.0, 1.0)


def verdict(
    xy_a: np.ndarray,
    heading_a: np.ndarray,
    fov_a: np.ndarray,
    xy_b: np.ndarray,
    heading_b: np.ndarray,
    fov_b: np.ndarray,
    rule: PoseRule,
) -> tuple[np.ndarray, np.ndarray]:
    """Each pair's label (1 positive, 0 negative, -1 none) and its cones' overlap."""
    xy_a, xy_b = np.atleast_2d(xy_a), np.atleast_2d(xy_b)
    dist = np.hypot(*(xy_a - xy_b).T)
    angle = turn(heading_a, heading_b)
    label = np.full(len(dist), -1, np.int8)
    label[(dist <= rule.near) & (angle >= rule.opposite)] = 0
    close = (dist <= rule.max_distance) & (angle <= rule.max_turn)
    overlap = np.zeros(len(dist))
    if close.any():
        idx = np.flatnonzero(close)
        overlap[idx] = cone_overlap(
            xy_a[idx],
            np.atleast_1d(heading_a)[idx],
            np.atleast_1d(fov_a)[idx],
            xy_b[idx],
            np.atleast_1d(heading_b)[idx],
            np.atleast_1d(fov_b)[idx],
            rule.depth,
        )
    label[close & (overlap >= rule.min_overlap)] = 1
    return label, overlap


def candidate_pairs(poses: pd.DataFrame, rule: PoseRule, min_gap: float = 0.0) -> pd.DataFrame:
    """Every candidate pair of a collection: ``poses`` has ``lat``, ``lon``, ``heading``,
    ``fov`` and optionally ``sequence`` and ``captured_at`` (seconds); frames of one sequence
    less than ``min_gap`` seconds apart are never a pair. Rows ``a``, ``b`` (positions in
    ``poses``, a < b), ``label`` (1 or 0), ``distance``, ``turn`` and ``overlap``."""
    from scipy.spatial import cKDTree

    xy = local_metres(poses["lat"].to_numpy(), poses["lon"].to_numpy())
    heading = poses["heading"].to_numpy(float)
    fov = poses["fov"].to_numpy(float)
    pairs = cKDTree(xy).query_pairs(rule.radius, output_type="ndarray")
    a, b = pairs[:, 0], pairs[:, 1]
    if "sequence" in poses and "captured_at" in poses and min_gap > 0 and len(a):
        seq = poses["sequence"].to_numpy(object)
        t = poses["captured_at"].to_numpy(float)
        same = (seq[a] == seq[b]) & pd.notna(seq[a])
        keep = ~(same & (np.abs(t[a] - t[b]) < min_gap))  # NaN times: not known to be close
        a, b = a[keep], b[keep]
    label, overlap = verdict(xy[a], heading[a], fov[a], xy[b], heading[b], fov[b], rule)
    found = label >= 0
    a, b = a[found], b[found]
    order = np.lexsort((b, a))
    a, b = a[order], b[order]
    return pd.DataFrame(
        {
            "a": a,
            "b": b,
            "label": label[found][order],
            "distance": np.hypot(*(xy[a] - xy[b]).T),
            "turn": turn(heading[a], heading[b]),
            "overlap": overlap[found][order],
        }
    )


def horizontal_fov(
    width: int | None,
    height: int | None,
    focal_35mm: float | None = None,
    focal_mm: float | None = None,
    sensor_width_mm: float | None = None,
) -> float | None:
    """The horizontal field of view in degrees from what EXIF says of the lens: the
    35 mm-equivalent focal length (equivalent by the diagonal, 43.27 mm, so the frame's width
    is its share of that diagonal; 36 mm when the size is not known), else the focal length
    and the sensor's width; None when neither is known."""
    if focal_35mm and focal_35mm > 0:
        across = 36.0
        if width and height:
            across = FULL_FRAME_DIAGONAL * width / math.hypot(width, height)
        return math.degrees(2 * math.atan(across / (2 * focal_35mm)))
    if focal_mm and focal_mm > 0 and sensor_width_mm and sensor_width_mm > 0:
        return math.degrees(2 * math.atan(sensor_width_mm / (2 * focal_mm)))
    return None
