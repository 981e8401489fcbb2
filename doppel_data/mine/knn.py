"""The KNN mislabel filter of the Doppelgangers supplement: the one writer of
``suspicious.parquet`` (mine-pairs runs it after matching, ``doppel-data filter`` alone).

A(i, j) = verified matches between images i and j; rows scaled to unit length; similarity =
dot product of rows (cosine). An image is flagged when, among its K most similar labelled
images (similarity > 0), fewer than ``min_agreement`` carry its label, given at least
``min_neighbours`` of them. Images filed under the wrong direction match the other facade's
photos best, so their neighbours out-vote their label.
"""

from __future__ import annotations

import logging

import numpy as np
import pandas as pd
import pyarrow as pa
import scipy.sparse as sp

from doppel_data import schemas
from doppel_data.mine.config import FilterConfig
from doppel_data.parquet_io import write_table
from doppel_data.scene import Scene

log = logging.getLogger(__name__)


def _neighbours(adj: sp.csr_matrix, n: int, knn_k: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices of each row's nearest rows by cosine, and which of them vote."""
    if n < 2 or adj.nnz == 0:
        return np.zeros((n, 0), int), np.zeros((n, 0), bool)
    from sklearn.neighbors import NearestNeighbors  # slow to import: only when needed

    k = min(knn_k + 1, n)
    nn = NearestNeighbors(n_neighbors=k, metric="cosine", algorithm="brute").fit(adj)
    dist, idx = nn.kneighbors(adj)
    valid = (idx != np.arange(n)[:, None]) & (dist < 1 - 1e-9)
    return idx, valid & (np.cumsum(valid, axis=1) <= knn_k)


def knn_votes(
    image_ids: list[str], directions: list[str], pairs: pd.DataFrame, config: FilterConfig
) -> pd.DataFrame:
    """One row per image: its neighbours' labels, the share that agree, and the verdict."""
    n = len(image_ids)
    index = {iid: i for i, iid in enumerate(image_ids)}
    ok = pairs["image_a"].isin(index) & pairs["image_b"].isin(index) & pairs["verified"]
    p = pairs.loc[ok]
    a = p["image_a"].map(index).to_numpy()
    b = p["image_b"].map(index).to_numpy()
    w = p["n_inliers"].to_numpy(float)
    adj = sp.coo_matrix((np.r_[w, w], (np.r_[a, b], np.r_[b, a])), shape=(n, n)).tocsr()
    labels = np.asarray(directions, dtype=object)
    idx, keep = _neighbours(adj, n, config.knn_k)
    same = keep & (labels[idx] == labels[:, None]) if idx.size else keep
    votes = keep.sum(axis=1)
    agreement = np.where(votes > 0, same.sum(axis=1) / np.maximum(votes, 1), np.nan)
    ids = np.asarray(image_ids, dtype=object)
    return pd.DataFrame(
        {
            "image_id": image_ids,
            "direction": directions,
            "neighbour_directions": [list(labels[idx[i][keep[i]]]) for i in range(n)],
            "neighbours": [list(ids[idx[i][keep[i]]]) for i in range(n)],
            "agreement": agreement,
            "flagged": (votes >= config.min_neighbours) & (agreement < config.min_agreement),
        }
    )


def write_suspicious(config: FilterConfig, scene: Scene, pairs: pd.DataFrame) -> pd.DataFrame:
    """Judge every labelled image of the scene on its mined pairs; write the votes."""
    images = scene.read_images()
    images = images[(images["status"] == "ok") & images["direction"].notna()]
    images = images.drop_duplicates("local_path")
    votes = knn_votes(images["image_id"].tolist(), images["direction"].tolist(), pairs, config)
    table = pa.Table.from_pylist(votes.to_dict("records"), schema=schemas.SUSPICIOUS)
    write_table(table, scene.suspicious)
    bad = set(votes.loc[votes["flagged"], "image_id"])
    touching = int((pairs["image_a"].isin(bad) | pairs["image_b"].isin(bad)).sum())
    log.info("flagged %d/%d images; %s/%s pairs suspicious",
             len(bad), len(votes), f"{touching:,}", f"{len(pairs):,}")  # fmt: skip
    return votes
