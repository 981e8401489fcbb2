"""Candidate pairs for large scenes: VLAD over the scene's own SIFT descriptors.

Nothing is downloaded: the visual words are k-means centres fitted on a sample of the
descriptors already in the COLMAP database.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from doppel_data.colmap.database import Database

N_WORDS = 64
SAMPLE_PER_IMAGE = 200


def vlad(db_path: Path, names: list[str], seed: int = 0) -> np.ndarray:
    """One L2-normalised VLAD vector per image name (rows in the order of ``names``)."""
    from sklearn.cluster import MiniBatchKMeans  # slow to import: only when needed

    db = Database(db_path)
    descs = [db.descriptors(n).astype(np.float32) for n in names]
    rng = np.random.default_rng(seed)
    sample = np.concatenate(
        [
            d[rng.choice(len(d), min(len(d), SAMPLE_PER_IMAGE), replace=False)]
            for d in descs
            if len(d)
        ]
    )
    words = min(N_WORDS, len(sample))
    km = MiniBatchKMeans(n_clusters=words, random_state=seed, n_init=3, batch_size=4096).fit(sample)
    out = np.zeros((len(names), words * sample.shape[1]), np.float32)
    for i, d in enumerate(descs):
        if not len(d):
            continue
        assign = km.predict(d)
        res = np.zeros((words, d.shape[1]), np.float32)
        np.add.at(res, assign, d - km.cluster_centers_[assign])
        res /= np.linalg.norm(res, axis=1, keepdims=True) + 1e-12  # intra-normalisation
        v = res.ravel()
        v = np.sign(v) * np.sqrt(np.abs(v))
        out[i] = v / (np.linalg.norm(v) + 1e-12)
    return out


def top_k_pairs(vectors: np.ndarray, names: list[str], k: int) -> list[tuple[str, str]]:
    """Each image with its k most similar others, as sorted unique name pairs."""
    sim = vectors @ vectors.T
    np.fill_diagonal(sim, -np.inf)
    k = min(k, len(names) - 1)
    nearest = (
        np.argpartition(-sim, k - 1, axis=1)[:, :k] if k > 0 else np.zeros((len(names), 0), int)
    )
    pairs = {tuple(sorted((names[i], names[j]))) for i in range(len(names)) for j in nearest[i]}
    return sorted(pairs)
