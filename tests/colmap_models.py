"""COLMAP binary models written from tracks, as COLMAP 3.x wrote them (``cameras.bin``,
``images.bin``, ``points3D.bin``; no rigs or frames): for the test bucket's models and the
benchmark's generated one. Points are written grouped by track length, each group by numpy
in one piece, so 20M observations take seconds."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

INVALID = np.uint64(2**64 - 1)  # COLMAP's invalid point id


def write_model(
    folder: Path,
    names: list[str],
    tracks: list[np.ndarray] | np.ndarray,
    *,
    size: tuple[int, int] = (640, 480),
    image_ids: list[int] | None = None,
) -> None:
    """A model of one camera, images ``names`` (ids ``image_ids``, default 1..n) and one
    3D point per track, a track being the rows (0-based, into ``names``) of the images that
    see it. A 2D array of tracks gives every point the same track length."""
    folder.mkdir(parents=True, exist_ok=True)
    ids = np.asarray(image_ids if image_ids is not None else range(1, len(names) + 1), np.uint32)
    with open(folder / "cameras.bin", "wb") as f:
        f.write(struct.pack("<QiiQQ3d", 1, 1, 0, size[0], size[1], 500.0, size[0] / 2, size[1] / 2))
    rows, points = _flat(tracks)
    order = np.lexsort((points, rows))  # each image's observations, by point
    obs_rows, obs_points = rows[order], points[order]
    idx = np.empty(len(rows), np.int64)  # a point's 2D index in its image
    starts = np.searchsorted(obs_rows, np.arange(len(names)))
    idx[order] = np.arange(len(rows)) - starts[obs_rows]
    _images(folder / "images.bin", names, ids, obs_rows, obs_points)
    _points(folder / "points3D.bin", rows, np.bincount(points, minlength=len(tracks)), ids, idx)


def _flat(tracks: list[np.ndarray] | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(tracks, np.ndarray):
        rows = tracks.astype(np.int64).ravel()
        points = np.repeat(np.arange(len(tracks), dtype=np.int64), tracks.shape[1])
        return rows, points
    lengths = np.array([len(t) for t in tracks], np.int64)
    rows = np.concatenate([np.asarray(t, np.int64) for t in tracks]) if tracks else np.zeros(0)
    return rows.astype(np.int64), np.repeat(np.arange(len(tracks), dtype=np.int64), lengths)


def _images(path: Path, names: list[str], ids: np.ndarray, rows: np.ndarray, points: np.ndarray):
    obs = np.dtype([("x", "<f8"), ("y", "<f8"), ("point", "<u8")])
    bounds = np.searchsorted(rows, np.arange(len(names) + 1))
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(names)))
        for k, name in enumerate(names):
            f.write(struct.pack("<I7dI", int(ids[k]), 1, 0, 0, 0, 0, 0, 0, 1))
            f.write(name.encode("utf-8") + b"\0")
            mine = points[bounds[k] : bounds[k + 1]]
            table = np.zeros(len(mine), obs)
            table["x"] = table["y"] = np.arange(len(mine))
            table["point"] = mine.astype(np.uint64) + 1  # point ids from 1
            f.write(struct.pack("<Q", len(mine)))
            f.write(table.tobytes())


def _points(path: Path, rows: np.ndarray, lengths: np.ndarray, ids: np.ndarray, idx: np.ndarray):
    """Points grouped by track length; ``rows`` and ``idx`` per observation, in track order."""
    offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(lengths)))
        for length in np.unique(lengths):
            sel = np.flatnonzero(lengths == length)
            dtype = np.dtype(
                [
                    ("id", "<u8"),
                    ("xyz", "<f8", 3),
                    ("rgb", "u1", 3),
                    ("error", "<f8"),
                    ("length", "<u8"),
                    ("track", "<u4", (int(length), 2)),
                ]
            )
            table = np.zeros(len(sel), dtype)
            table["id"] = sel + 1
            table["xyz"][:, 2] = 5.0
            table["error"] = 0.5
            table["length"] = length
            if length:
                at = offsets[sel][:, None] + np.arange(length)
                table["track"][:, :, 0] = ids[rows[at]]
                table["track"][:, :, 1] = idx[at]
            f.write(table.tobytes())
