"""hloc's files (cvg/Hierarchical-Localization), written and read in exactly its layout.

- a pairs file: ``name0 name1`` a line;
- ``features.h5``: a group per image name (a name with ``/`` is nested groups) holding
  ``keypoints`` (N x 2 float32, hloc's pixels: COLMAP's minus 0.5), ``scores`` and
  ``image_size``, and for SIFT ``descriptors`` (D x N);
- ``matches.h5``: a group per pair, named as hloc's ``names_to_pair`` names it (each name's
  ``/`` made ``-``, the two joined by ``/``; older files join them by ``_``), holding
  ``matches0`` (int32, for each keypoint of the first image the index of its match in the
  second, -1 for none) and ``matching_scores0`` (float32).

A pair is looked up in either order and under both separators, as hloc's ``find_pair`` does;
found in the other order, its matches are flipped.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from doppel_data.errors import UsageError

COLMAP_SHIFT = 0.5  # COLMAP puts pixel centres at +0.5; hloc at integers


def pair_name(name0: str, name1: str, separator: str = "/") -> str:
    return separator.join((name0.replace("/", "-"), name1.replace("/", "-")))


def open_h5(path: Path, mode: str = "r") -> Any:
    """An HDF5 file; one line (exit 2) for a file that is not one."""
    import h5py

    if mode == "r" and not path.is_file():
        raise UsageError(f"{path}: no such file")
    try:
        return h5py.File(str(path), mode, libver="latest")
    except OSError as e:
        raise UsageError(f"{path}: not an HDF5 file ({e})") from None


def write_features(
    h5: Any,
    name: str,
    keypoints: np.ndarray,
    image_size: tuple[int, int],
    scores: np.ndarray | None = None,
    descriptors: np.ndarray | None = None,
) -> None:
    group = h5.create_group(name)
    group.create_dataset("keypoints", data=np.asarray(keypoints, np.float32))
    n = len(keypoints)
    group.create_dataset(
        "scores", data=np.ones(n, np.float32) if scores is None else scores.astype(np.float32)
    )
    group.create_dataset("image_size", data=np.asarray(image_size))
    if descriptors is not None:
        group.create_dataset("descriptors", data=np.asarray(descriptors, np.float32))


def write_matches(
    h5: Any, name0: str, name1: str, matches: np.ndarray, scores: np.ndarray, n0: int
) -> None:
    """``matches`` (M x 2 index pairs into the two images' keypoints) as ``matches0``."""
    matches0 = np.full(n0, -1, np.int32)
    scores0 = np.zeros(n0, np.float32)
    matches0[matches[:, 0]] = matches[:, 1]
    scores0[matches[:, 0]] = scores
    group = h5.create_group(pair_name(name0, name1))
    group.create_dataset("matches0", data=matches0)
    group.create_dataset("matching_scores0", data=scores0)


def keypoints(h5: Any, name: str) -> np.ndarray | None:
    """An image's keypoints (hloc's pixels), or None when the file has no such image."""
    if name not in h5 or "keypoints" not in h5[name]:
        return None
    return np.asarray(h5[name]["keypoints"], np.float64)


def matches(h5: Any, name0: str, name1: str) -> tuple[np.ndarray, np.ndarray] | None:
    """(M x 2 index pairs, scores) of a pair in (name0, name1) order, or None without a
    group for it in either order or naming."""
    for separator in ("/", "_"):
        for a, b, flip in ((name0, name1, False), (name1, name0, True)):
            pair = pair_name(a, b, separator)
            if pair in h5 and "matches0" in h5[pair]:
                m0 = np.asarray(h5[pair]["matches0"])
                scores = np.asarray(h5[pair]["matching_scores0"], np.float32)
                idx = np.nonzero(m0 != -1)[0]
                found = np.stack([idx, m0[idx]], -1).astype(np.int64)
                return (found[:, ::-1] if flip else found), scores[idx]
    return None


def read_pairs(path: Path) -> list[tuple[str, str]]:
    """The pairs of a pairs file; one line (exit 2) for a malformed one."""
    if not path.is_file():
        raise UsageError(f"{path}: no such pairs file")
    out = []
    for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        parts = line.split()
        if not parts or parts[0].startswith("#"):
            continue
        if len(parts) < 2:
            raise UsageError(f"{path}:{n}: a pairs line is 'name0 name1'")
        out.append((parts[0], parts[1]))
    return out
