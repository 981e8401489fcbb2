"""COLMAP's binary models read for co-visibility alone: which registered image saw which 3D
point, fast enough for MegaScenes' largest models.

``pycolmap.Reconstruction`` builds a Python object per track element, so a model with 20M
observations takes minutes to walk; here ``images.bin`` is read for its ids and names
(its 2D points skipped) and ``points3D.bin`` for its tracks, each track's bytes cut out of
the file and read by numpy in one piece. The format is COLMAP's (``src/colmap/scene/
reconstruction_io.cc``), little-endian:

- ``images.bin``: ``uint64`` count, then per image ``uint32`` id, 7 ``double`` (qvec,
  tvec), ``uint32`` camera id, the name ending in a NUL, ``uint64`` n, n x (2 ``double``,
  ``uint64`` point id);
- ``points3D.bin``: ``uint64`` count, then per point ``uint64`` id, 3 ``double``, 3
  ``uint8``, ``double`` error, ``uint64`` track length t, t x (``uint32`` image id,
  ``uint32`` 2D point index).

A file cut short, or one that is not in this format, is a :class:`ModelError` naming it.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np
import pandas as pd
import scipy.sparse as sp

from doppel_data.errors import UsageError

MODEL_FILES = ("cameras.bin", "images.bin", "points3D.bin")
IMAGE_HEAD = struct.Struct("<I7dI")  # id, qvec, tvec, camera id
POINT_HEAD = 43  # id, xyz, rgb, error: the bytes before a point's track length
ELEMENT = 8  # image id, 2D point index
OBSERVATION = 24  # x, y, point id of an image's 2D point
U64 = struct.Struct("<Q")
MAX_NAME = 4096  # bytes of an image name at most (a guard against a file with no NUL)


class ModelError(UsageError):
    """A model file that is cut short or not COLMAP's binary format."""


@dataclass(frozen=True)
class Tracks:
    """A model's registered images and, per observation, the image row and the point."""

    image_ids: np.ndarray  # uint32, one per registered image, in file order
    names: list[str]
    image_rows: np.ndarray  # int64 row of ``image_ids`` per observation
    points: np.ndarray  # int64 index of the point (in file order) per observation

    @property
    def n_points(self) -> int:
        return int(self.points.max()) + 1 if len(self.points) else 0


def check_files(folder: Path) -> None:
    """All three files of a model, or one line naming what is missing."""
    missing = [f for f in MODEL_FILES if not (folder / f).is_file()]
    if missing:
        raise ModelError(f"{folder}: not a COLMAP model (no {', '.join(missing)})")


def read_tracks(folder: Path) -> Tracks:
    """The model in ``folder`` (``images.bin`` and ``points3D.bin``; ``cameras.bin`` checked
    to be there) as :class:`Tracks`."""
    check_files(folder)
    image_ids, names = read_image_names(folder / "images.bin")
    element_images, points = read_point_tracks(folder / "points3D.bin")
    order = np.argsort(image_ids, kind="stable")
    found = np.searchsorted(image_ids, element_images, sorter=order)
    found = np.minimum(found, len(image_ids) - 1) if len(image_ids) else found
    rows = order[found] if len(image_ids) else found
    if len(element_images) and (
        not len(image_ids) or not np.array_equal(image_ids[rows], element_images)
    ):
        bad = element_images[~np.isin(element_images, image_ids)][0]
        raise ModelError(
            f"{folder / 'points3D.bin'}: a track names image {bad}, which images.bin lacks "
            "(not a COLMAP model, or files of two models)"
        )
    return Tracks(image_ids, names, rows.astype(np.int64), points)


def _count(head: bytes, path: Path, least: int, size: int) -> int:
    """The leading count, refused when even ``least`` bytes per entry would not fit."""
    if len(head) < U64.size:
        raise ModelError(f"{path}: cut short ({len(head)} bytes)")
    (count,) = U64.unpack_from(head, 0)
    if count * least > size - U64.size:
        raise ModelError(
            f"{path}: says {count:,} entries, which {size:,} bytes cannot hold "
            "(cut short, or not COLMAP's binary format)"
        )
    return int(count)


def read_image_names(path: Path) -> tuple[np.ndarray, list[str]]:
    """(ids, names) of ``images.bin``, read image by image with each image's 2D points
    skipped (they are most of the file: 24 bytes an observation)."""
    size = path.stat().st_size
    ids: list[int] = []
    names: list[str] = []
    with open(path, "rb") as f:
        count = _count(f.read(U64.size), path, IMAGE_HEAD.size + 1 + U64.size, size)
        try:
            for _ in range(count):
                ids.append(IMAGE_HEAD.unpack(f.read(IMAGE_HEAD.size))[0])
                names.append(_name(f).decode("utf-8"))
                (n,) = U64.unpack(f.read(U64.size))
                f.seek(OBSERVATION * n, 1)
        except (struct.error, UnicodeDecodeError) as e:
            raise ModelError(
                f"{path}: cut short or not COLMAP's format at byte {f.tell():,} ({e})"
            ) from None
        _end(size, f.tell(), path)
    if len(set(ids)) != len(ids):
        raise ModelError(f"{path}: an image id is used twice (not COLMAP's format)")
    return np.asarray(ids, np.uint32), names


def _name(f: BinaryIO) -> bytes:
    """Bytes up to the next NUL (consumed)."""
    out = bytearray()
    while (byte := f.read(1)) != b"\0":
        if not byte or len(out) > MAX_NAME:
            raise struct.error("an image name without its end")
        out += byte
    return bytes(out)


def read_point_tracks(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(image id, point index) of every track element of ``points3D.bin``."""
    data = path.read_bytes()
    count = _count(data, path, POINT_HEAD + U64.size, len(data))
    view = memoryview(data)
    pieces, lengths = [], []
    at = U64.size
    try:
        for _ in range(count):
            (length,) = U64.unpack_from(data, at + POINT_HEAD)
            start = at + POINT_HEAD + U64.size
            at = start + ELEMENT * length
            pieces.append(view[start:at])
            lengths.append(length)
    except struct.error as e:
        raise ModelError(f"{path}: cut short or not COLMAP's format at byte {at} ({e})") from None
    _end(len(data), at, path)
    elements = np.frombuffer(b"".join(pieces), dtype="<u4").reshape(-1, 2)
    points = np.repeat(np.arange(count, dtype=np.int64), np.asarray(lengths, np.int64))
    return elements[:, 0].copy(), points


def _end(size: int, at: int, path: Path) -> None:
    if at > size:
        raise ModelError(f"{path}: cut short ({size:,} bytes, {at:,} needed)")
    if at < size:
        raise ModelError(f"{path}: {size - at:,} bytes after the last entry (not COLMAP's format)")


def overlaps(tracks: Tracks) -> pd.DataFrame:
    """Every co-visible pair of registered images: D2-Net's overlap, C[i,j]/C[i,i] of the
    image x point incidence matrix (C = A·Aᵀ, a point counted once per image however often
    it is observed there), the smaller of both directions. Columns ``name_a``, ``name_b``
    (``name_a`` the image first in the file), ``shared`` and ``overlap``."""
    n_images = len(tracks.image_ids)
    a = sp.csr_matrix(
        (np.ones(len(tracks.points), np.int32), (tracks.image_rows, tracks.points)),
        shape=(n_images, max(1, tracks.n_points)),
    )
    a.data[:] = 1  # duplicates were summed: an image sees a point once
    c = sp.triu(a @ a.T, k=1).tocoo()
    seen = np.asarray(a.sum(axis=1)).ravel()
    i, j, n = c.row, c.col, c.data
    order = np.lexsort((j, i))
    i, j, n = i[order], j[order], n[order]
    score = np.minimum(n / seen[i], n / seen[j])
    names = np.asarray(tracks.names, dtype=object)
    return pd.DataFrame(
        {"name_a": names[i], "name_b": names[j], "shared": n.astype(np.int64), "overlap": score}
    )


def find_models(root: Path) -> list[tuple[str, Path, Path]]:
    """(scene, model folder, image folder) for every COLMAP model under ``root``: MegaDepth
    v1's ``<scene>/sparse/manhattan/<k>`` beside ``<scene>/images``, D2-Net's
    ``<scene>/{images,sparse}``, or any model with an ``images`` folder above it, the scene
    named by that folder's parent."""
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
