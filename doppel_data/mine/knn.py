"""The KNN mislabel filter of the Doppelgangers supplement, and ``doppel-data filter``.

A(i, j) = verified matches between images i and j; rows scaled to unit length; similarity =
dot product of rows (cosine). An image is flagged when, among its K most similar labelled
images (similarity > 0), fewer than ``min_agreement`` carry its label, given at least
``min_neighbours`` of them. Images filed under the wrong direction match the other facade's
photos best, so their neighbours out-vote their label.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import scipy.sparse as sp

from doppel_data.config import option
from doppel_data.parquet_io import write_table

log = logging.getLogger(__name__)

SUSPICIOUS = pa.schema(
    [
        ("image_id", pa.string()),
        ("direction", pa.string()),
        ("neighbour_directions", pa.list_(pa.string())),
        ("neighbours", pa.list_(pa.string())),
        ("agreement", pa.float64()),
        ("flagged", pa.bool_()),
    ]
)


@dataclass(kw_only=True)
class FilterConfig:
    """How the KNN filter decides that an image is filed under the wrong direction."""

    knn_k: int = option(5, help="Neighbours that vote on each image's label.")
    min_agreement: float = option(
        0.5, help="Flag an image when fewer than this share of its neighbours agree."
    )
    min_neighbours: int = option(2, help="Images with fewer matched neighbours are not judged.")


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
    k = min(config.knn_k + 1, n)
    if n < 2 or adj.nnz == 0:
        idx = np.zeros((n, 0), int)
        keep = np.zeros((n, 0), bool)
    else:
        from sklearn.neighbors import NearestNeighbors  # slow to import: only when needed

        nn = NearestNeighbors(n_neighbors=k, metric="cosine", algorithm="brute").fit(adj)
        dist, idx = nn.kneighbors(adj)
        valid = (idx != np.arange(n)[:, None]) & (dist < 1 - 1e-9)
        keep = valid & (np.cumsum(valid, axis=1) <= config.knn_k)
    same = keep & (labels[idx] == labels[:, None]) if idx.size else keep
    votes = keep.sum(axis=1)
    agreement = np.where(votes > 0, same.sum(axis=1) / np.maximum(votes, 1), np.nan)
    flagged = (votes >= config.min_neighbours) & (agreement < config.min_agreement)
    neighbour_dirs = [list(labels[idx[i][keep[i]]]) for i in range(n)]
    ids = np.asarray(image_ids, dtype=object)
    neighbours = [list(ids[idx[i][keep[i]]]) for i in range(n)]
    return pd.DataFrame(
        {
            "image_id": image_ids,
            "direction": directions,
            "neighbour_directions": neighbour_dirs,
            "neighbours": neighbours,
            "agreement": agreement,
            "flagged": flagged,
        }
    )


def run(config: FilterConfig, scene_dir: Path) -> Path:
    """Judge every labelled image of a mined scene; mark pairs touching a flagged one."""
    from doppel_data.mine.stage import PAIRS_SCHEMA

    pairs_path = scene_dir / "pairs.parquet"
    if not pairs_path.exists():
        from doppel_data.errors import UsageError

        raise UsageError(f"{pairs_path} is missing: run `doppel-data mine-pairs {scene_dir}` first")
    pairs = pd.read_parquet(pairs_path)
    images = pd.read_parquet(scene_dir / "images.parquet")
    images = images[(images["status"] == "ok") & images["direction"].notna()]
    images = images.drop_duplicates("local_path")
    votes = knn_votes(images["image_id"].tolist(), images["direction"].tolist(), pairs, config)
    table = pa.Table.from_pylist(votes.to_dict("records"), schema=SUSPICIOUS)  # also when empty
    write_table(table, scene_dir / "suspicious.parquet")
    bad = set(votes.loc[votes["flagged"], "image_id"])
    pairs["suspicious"] = pairs["image_a"].isin(bad) | pairs["image_b"].isin(bad)
    write_table(pa.Table.from_pandas(pairs, schema=PAIRS_SCHEMA, preserve_index=False), pairs_path)
    log.info(
        "flagged %d/%d images; %s/%s pairs suspicious",
        len(bad), len(votes), f"{int(pairs['suspicious'].sum()):,}", f"{len(pairs):,}",
    )  # fmt: skip
    return scene_dir / "suspicious.parquet"
