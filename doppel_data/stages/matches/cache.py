"""The match cache: one file per (image a, image b, matcher settings), by content.

A key is the sha1 of both images' sha1 (in order: a pair and its swap are two files) and of
the matcher's fingerprint, so that a rebuilt manifest (another seed, more scenes) finds every
match already computed. Files are the official format, a pickled dict ``{"kpt0", "kpt1",
"conf"}`` saved by ``np.save``, written atomically.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np

from doppel_data.scene.files import atomic_path


def key(sha1_a: str, sha1_b: str, matcher: str) -> str:
    return hashlib.sha1(f"{sha1_a}|{sha1_b}|{matcher}".encode()).hexdigest()


def path(cache_dir: Path, k: str) -> Path:
    return cache_dir / k[:2] / f"{k}.npy"


def write(file: Path, kpt0: np.ndarray, kpt1: np.ndarray, conf: np.ndarray) -> None:
    tmp = atomic_path(file)
    try:
        with open(tmp, "wb") as f:
            data = {
                "kpt0": np.asarray(kpt0, np.float32),
                "kpt1": np.asarray(kpt1, np.float32),
                "conf": np.asarray(conf, np.float32),
            }
            np.save(f, np.array(data, dtype=object), allow_pickle=True)
        os.replace(tmp, file)
    finally:
        tmp.unlink(missing_ok=True)


def read(file: Path) -> dict[str, np.ndarray]:
    data: dict[str, np.ndarray] = np.load(file, allow_pickle=True).item()
    return data
