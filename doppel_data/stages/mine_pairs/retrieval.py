"""Candidate pairs for large scenes: VLAD over the scene's own SIFT descriptors, streamed.

Nothing is downloaded: the visual words are k-means centres fitted on a sample of the
descriptors already in the COLMAP database. Memory is O(N·d + N·k), never O(N²) or
O(all descriptors): descriptors are read one image at a time, each image's VLAD vector is kept
as float16 (no loss of recall), and the top k are found one block of rows at a time. Past
``FULL_BYTES`` of float32 vectors (32,768 images) they are reduced by PCA, fitted on a sample:
PCA costs a little recall (0.950 -> 0.943 at 300 images, docs/benchmarks.md), so it is kept
for the scenes that need it; whitening, which helps on large generic collections, loses
most of it on one scene's own vectors.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from doppel_data.colmap.database import Database
from doppel_data.progress import progress_bar

log = logging.getLogger(__name__)

N_WORDS = 64
SAMPLE_PER_IMAGE = 200  # descriptors of an image in the k-means sample
SAMPLE_IMAGES = 1000  # images in the k-means sample: 200,000 descriptors at most
FULL_BYTES = 1 << 30  # float32 vectors kept whole up to this size; PCA above
PCA_DIMS = 1024  # VLAD dimensions kept by the PCA (64 words x 128 = 8,192 before)
PCA_SAMPLE = 4096  # VLAD vectors the PCA is fitted on
BLOCK = 1024  # rows of the similarity matrix at once (BLOCK x N float32)
# what decides the candidates beyond k and the features: a candidates file is keyed by it
SETTINGS = {
    "words": N_WORDS,
    "sample": [SAMPLE_PER_IMAGE, SAMPLE_IMAGES],
    "pca": [FULL_BYTES, PCA_DIMS, PCA_SAMPLE],
    "version": 3,
}


def vectors(db_path: Path, names: list[str], seed: int = 0) -> np.ndarray:
    """One L2-normalised descriptor per image name (rows in the order of ``names``), reduced
    by PCA past ``FULL_BYTES``."""
    db = Database(db_path)
    rng = np.random.default_rng(seed)
    centres = visual_words(db, names, rng)
    full = np.zeros((len(names), centres.size), np.float16)
    with progress_bar("VLAD", total=len(names), unit="images") as advance:
        for i, d in enumerate(db.iter_descriptors(names)):
            full[i] = vlad(d, centres)
            advance(1)
    return reduce(full, 0 if full.size * 4 <= FULL_BYTES else PCA_DIMS, rng)


def visual_words(db: Database, names: list[str], rng: np.random.Generator) -> np.ndarray:
    """k-means centres of a sample of the scene's descriptors (a sample of its images)."""
    from sklearn.cluster import MiniBatchKMeans  # slow to import: only when needed

    chosen = sorted(rng.choice(len(names), min(len(names), SAMPLE_IMAGES), replace=False))
    parts = []
    for d in db.iter_descriptors([names[i] for i in chosen]):
        if len(d):
            parts.append(d[rng.choice(len(d), min(len(d), SAMPLE_PER_IMAGE), replace=False)])
    if not parts:
        return np.zeros((1, 128), np.float32)
    sample = np.concatenate(parts).astype(np.float32)
    words = min(N_WORDS, len(sample))
    km = MiniBatchKMeans(
        n_clusters=words, random_state=int(rng.integers(2**31)), n_init=3, batch_size=4096
    ).fit(sample)
    return km.cluster_centers_.astype(np.float32)


def vlad(
    descriptors: np.ndarray, centres: np.ndarray, *, unit_residuals: bool = True
) -> np.ndarray:
    """Intra-normalised, power-normalised VLAD of one image (zeros when it has no features).

    Each residual is scaled to unit length before it is summed (Delhumeau et al. 2013), so a
    descriptor far from its word does not outweigh the rest: +0.003 to 0.004 recall of
    exhaustive's verified pairs on every seed measured (docs/benchmarks.md).
    """
    if not len(descriptors):
        return np.zeros(centres.size, np.float32)
    d = descriptors.astype(np.float32)
    assign = np.argmin((centres**2).sum(1) - 2 * d @ centres.T, axis=1)
    residuals = d - centres[assign]
    if unit_residuals:
        residuals /= np.linalg.norm(residuals, axis=1, keepdims=True) + 1e-12
    member = np.zeros((len(d), len(centres)), np.float32)
    member[np.arange(len(d)), assign] = 1
    out = member.T @ residuals  # residuals summed per word: one matrix product
    out /= np.linalg.norm(out, axis=1, keepdims=True) + 1e-12
    v = out.ravel()
    v = np.sign(v) * np.sqrt(np.abs(v))
    return v / (np.linalg.norm(v) + 1e-12)


def reduce(full: np.ndarray, dims: int, rng: np.random.Generator) -> np.ndarray:
    """PCA to ``dims`` (fitted on a sample of rows; 0: none), then unit rows, float32."""
    n, width = full.shape
    basis, mean = None, np.zeros(width, np.float32)
    if 0 < dims < min(n, width):  # the top components only: a full SVD takes minutes
        from sklearn.utils.extmath import randomized_svd

        sample = full[np.sort(rng.choice(n, min(n, PCA_SAMPLE), replace=False))]
        sample = sample.astype(np.float32)
        mean = sample.mean(axis=0)
        _, _, vt = randomized_svd(sample - mean, dims, random_state=int(rng.integers(2**31)))
        basis = vt.T.astype(np.float32)
        log.info("retrieval: VLAD reduced by PCA to %d dimensions (%s images)", dims, f"{n:,}")
    out = np.empty((n, width if basis is None else basis.shape[1]), np.float32)
    for start in range(0, n, BLOCK):  # one block in float32 at a time
        rows = full[start : start + BLOCK].astype(np.float32) - mean
        out[start : start + BLOCK] = rows if basis is None else rows @ basis
    out /= np.linalg.norm(out, axis=1, keepdims=True) + 1e-12
    return out


def top_k(vectors: np.ndarray, k: int) -> np.ndarray:
    """Each row with its k most similar other rows: unique index pairs (i < j), sorted."""
    n = len(vectors)
    k = min(k, n - 1)
    if k <= 0:
        return np.zeros((0, 2), np.int64)
    found = []
    with progress_bar("nearest images", total=n, unit="images") as advance:
        for start in range(0, n, BLOCK):
            sim = vectors[start : start + BLOCK] @ vectors.T
            rows = np.arange(start, start + len(sim))
            sim[rows - start, rows] = -np.inf
            nearest = np.argpartition(-sim, k - 1, axis=1)[:, :k]
            i, j = np.repeat(rows, k), nearest.ravel()
            found.append(np.minimum(i, j) * n + np.maximum(i, j))
            advance(len(rows))
    keys = np.unique(np.concatenate(found))
    return np.stack([keys // n, keys % n], axis=1)


def candidate_pairs(db_path: Path, names: list[str], k: int) -> np.ndarray:
    """Index pairs into ``names`` that retrieval proposes for matching."""
    pairs = top_k(vectors(db_path, names), k)
    log.info(
        "retrieval: %s candidate pairs for %s images (top %d each)",
        f"{len(pairs):,}",
        f"{len(names):,}",
        k,
    )
    return pairs
