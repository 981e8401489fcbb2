"""The mislabel filter: the one writer of ``suspicious.parquet`` (mine-pairs runs it after
matching, ``doppel-data filter`` alone). Two rules judge each labelled image; ``--rule``
picks the verdict, and both rules' evidence is written for the review page and the report.

- ``margin`` (the default): how much more a photo matches another side than its own. For a
  photo of side L, own = its mean verified matches over the pairs it has with L's other
  photos, other = the same with the side it matches best; margin = log((other+1)/(own+1)).
  Where two sides look alike every photo of L has a high margin, so a photo is flagged only
  when its margin is above 0 and stands out from its own side's: more than ``margin_z``
  robust deviations (1.4826 x MAD, at least :data:`SPREAD_FLOOR`) above the side's median (a
  side of fewer than :data:`MIN_SIDE` photos is compared with the whole scene). A misfiled
  photo is connected like the other side's photos and unlike its own side's: that is what
  stands out. docs/mine.md has the measurements that chose it.
- ``paper`` (the Doppelgangers supplement, A.1): A(i, j) = verified matches; rows scaled to
  unit length; similarity = dot product of rows (cosine). An image is flagged when, among its
  K most similar labelled images (similarity > 0), fewer than ``min_agreement`` carry its
  label, given at least ``min_neighbours`` of them. Where the two sides look alike, a correct
  photo's neighbours come from both sides and it is out-voted.
"""

from __future__ import annotations

import logging
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, TypeAlias

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import scipy.sparse as sp

from doppel_data.executors import usable_cores
from doppel_data.labels import decisions, noise
from doppel_data.progress import progress_bar
from doppel_data.scene import schemas
from doppel_data.scene.files import write_table
from doppel_data.scene.folder import Scene
from doppel_data.stages.mine_pairs import judge as judge_rule
from doppel_data.stages.mine_pairs.config import FilterConfig

log = logging.getLogger(__name__)


ROW_BLOCK = 8192  # rows of A·Aᵀ a call: progress shows, and memory stays O(block + N·k)
TIE_SLACK = 4  # extra neighbours fetched so that ties at the k-th place break by index


def _neighbours(adj: sp.csr_matrix, n: int, knn_k: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices of each row's nearest rows by cosine, and which of them vote.

    Only images that share a matched neighbour have a similarity above 0, so the product of
    the row-normalised adjacency with its transpose, sparse and cut to its top entries per
    row as it is computed, finds them without an N x N matrix.
    """
    width = min(knn_k, max(n - 1, 0))
    if n < 2 or adj.nnz == 0:
        return np.zeros((n, width), int), np.zeros((n, width), bool)
    from sparse_dot_topn import sp_matmul_topn  # compiled; only when needed

    # adj is symmetric: scaling its rows gives the unit rows, scaling its columns their transpose
    counts = np.diff(adj.indptr)
    nonempty = counts > 0
    squares = np.zeros(n)  # each row's sum of squares, without a copy of A
    squares[nonempty] = np.add.reduceat(adj.data**2, adj.indptr[:-1][nonempty])
    norms = np.sqrt(squares)
    inverse = 1 / np.where(norms > 0, norms, 1)
    rows = np.repeat(np.arange(n), counts)
    unit = sp.csr_matrix((adj.data * inverse[rows], adj.indices, adj.indptr), shape=adj.shape)
    unit_t = sp.csr_matrix((adj.data * inverse[adj.indices], adj.indices, adj.indptr), adj.shape)
    fetch = min(knn_k + 1 + TIE_SLACK, n)
    idx = np.zeros((n, width), np.int64)
    keep = np.zeros((n, width), bool)
    with progress_bar("KNN filter", total=n, unit="images") as advance:
        for start in range(0, n, ROW_BLOCK):
            stop = min(start + ROW_BLOCK, n)
            top = sp_matmul_topn(unit[start:stop], unit_t, top_n=fetch, n_threads=usable_cores())
            idx[start:stop], keep[start:stop] = _top_rows(top, start, width)
            advance(stop - start)
    return idx, keep


def _top_rows(top: sp.csr_matrix, start: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``width`` most similar other rows of each row, most similar first, ties by index."""
    rows = np.repeat(np.arange(top.shape[0]), np.diff(top.indptr))
    cols, sims = top.indices.astype(np.int64), top.data
    ok = (cols != rows + start) & (sims > 1e-9)  # not itself; similarity > 0
    rows, cols, sims = rows[ok], cols[ok], sims[ok]
    order = np.lexsort((cols, -np.round(sims, 9), rows))  # sums in another order: equal
    rows, cols = rows[order], cols[order]
    first = np.searchsorted(rows, np.arange(top.shape[0]))
    rank = np.arange(len(rows)) - first[rows]
    take = rank < width
    idx = np.zeros((top.shape[0], width), np.int64)
    keep = np.zeros((top.shape[0], width), bool)
    idx[rows[take], rank[take]] = cols[take]
    keep[rows[take], rank[take]] = True
    return idx, keep


Pairs: TypeAlias = Any  # a DataFrame (mine-pairs) or an arrow table (the filter)


def _column(pairs: Pairs, name: str) -> pa.ChunkedArray:
    if isinstance(pairs, pa.Table):
        return pairs.column(name)
    return pa.chunked_array([pa.array(pairs[name])])


def _positions(column: pa.ChunkedArray, image_ids: pa.Array) -> np.ndarray:
    """Each value's index in ``image_ids`` (-1 when absent): arrow hashes ten million ids of
    an arrow column in about a second (a dictionary-encoded read, or a pandas column of
    Python strings, costs more than that)."""
    found = pc.index_in(column.cast(pa.string()), value_set=image_ids)
    return found.fill_null(-1).to_numpy().astype(np.int64)


def _numbers(pairs: Pairs, name: str, dtype: type) -> np.ndarray:
    column = _column(pairs, name)
    return column.to_numpy().astype(dtype) if column.num_chunks else np.zeros(0, dtype)


def has_evidence(pairs: Pairs) -> bool:
    """Whether the pairs carry where their inliers fall (mine-pairs' own; not adopted ones)."""
    names = pairs.schema.names if isinstance(pairs, pa.Table) else list(pairs.columns)
    return all(c in names for c in judge_rule.EVIDENCE)


def _evidence_doubts(
    labels: np.ndarray, pairs: Pairs, graph: tuple[np.ndarray, np.ndarray, np.ndarray], cut: float
) -> tuple[np.ndarray, np.ndarray] | None:
    a, b, _ = graph
    found = judge_rule.Pairs(
        a,
        b,
        _numbers(pairs, "n_inliers", float),
        _numbers(pairs, "verified", bool),
        *(_numbers(pairs, c, float) for c in judge_rule.EVIDENCE),
    )
    return judge_rule.doubts(labels, found, cut)


def _by_evidence(
    config: FilterConfig,
    labels: np.ndarray,
    pairs: Pairs,
    graph: tuple[np.ndarray, np.ndarray, np.ndarray],
    judged: np.ndarray,
    sides: dict[str, np.ndarray],
) -> tuple[str, np.ndarray]:
    """The rule that judged (evidence, or margin where the pairs carry no evidence) and each
    photo's doubt; the side each photo more likely shows goes into ``sides``."""
    found = (
        _evidence_doubts(labels, pairs, graph, config.max_doubt) if has_evidence(pairs) else None
    )
    if found is None:
        log.warning(
            "no pair evidence to weigh (pairs without keypoints, or a side of fewer than %d "
            "photos): the margin rule judges this scene",
            judge_rule.MIN_SIDE,
        )
        return "margin", np.full(len(labels), np.nan)
    names: np.ndarray = np.unique(labels.astype(str))
    other = names[np.maximum(found[1], 0)].astype(object)
    other[found[1] < 0] = None
    sides["other_direction"] = other
    return "evidence", np.where(judged, found[0], np.nan)


def edges(image_ids: list[str], pairs: Pairs) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Both images' positions in ``image_ids`` of every pair (-1: not a judged image), and
    its weight: its verified matches, 0 for a pair that did not verify."""
    values = pa.array(image_ids, pa.string())
    with ThreadPoolExecutor(2) as pool:  # arrow hashes without the GIL: both sides at once
        a, b = pool.map(
            lambda side: _positions(_column(pairs, side), values), ("image_a", "image_b")
        )
    w = np.where(_numbers(pairs, "verified", bool), _numbers(pairs, "n_inliers", float), 0.0)
    return a, b, w


SPREAD_FLOOR = 0.1  # margin rule: the least spread of a side's margins (log units)
MIN_SIDE = 3  # margin rule: a side with fewer judged photos is compared with the whole scene


def _side_margins(
    labels: np.ndarray, a: np.ndarray, b: np.ndarray, w: np.ndarray
) -> dict[str, np.ndarray]:
    """Each image's mean verified matches with its own side and with the other side it
    matches best (over the pairs it has with them), and the margin between the two."""
    n = len(labels)
    names, code = np.unique(labels.astype(str), return_inverse=True)
    k = len(names)
    both_a, both_b, both_w = np.r_[a, b], np.r_[b, a], np.r_[w, w]
    cell = both_a * k + code[both_b]
    total = np.bincount(cell, weights=both_w, minlength=n * k).reshape(n, k)
    tried = np.bincount(cell, minlength=n * k).reshape(n, k)
    mean = total / np.maximum(tried, 1)
    rows = np.arange(n)
    own = mean[rows, code]
    others = mean.copy()
    others[rows, code] = -1.0
    best = others.argmax(axis=1) if k > 1 else np.zeros(n, np.int64)
    other = others[rows, best] if k > 1 else np.zeros(n)
    return {
        "own_matches": own,
        "other_direction": names[best].astype(object) if k > 1 else np.full(n, None, object),
        "other_matches": other,
        "margin": np.log((other + 1) / (own + 1)),
        "partners": np.bincount(both_a[both_w > 0], minlength=n),
    }


def _scores(margin: np.ndarray, labels: np.ndarray, judged: np.ndarray) -> np.ndarray:
    """Each margin in robust deviations above its side's median (NaN: not judged)."""
    score = np.full(len(margin), np.nan)
    labels = labels.astype(str)
    for side in np.unique(labels[judged]):
        members = judged & (labels == side)
        base = margin[members] if members.sum() >= MIN_SIDE else margin[judged]
        median = np.median(base)
        spread = max(1.4826 * np.median(np.abs(base - median)), SPREAD_FLOOR)
        score[members] = (margin[members] - median) / spread
    return score


def judge(
    image_ids: list[str],
    directions: list[str],
    pairs: Pairs,
    config: FilterConfig,
    graph: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> pd.DataFrame:
    """One row per image: both rules' evidence (its neighbours' labels and the share that
    agree; its matches with its own and the other side, the margin and its score) and the
    verdict of ``config.rule`` (``graph``: :func:`edges` of ``pairs``, when the caller has
    them already)."""
    n = len(image_ids)
    graph = graph if graph is not None else edges(image_ids, pairs)
    a, b, w = graph
    known = (a >= 0) & (b >= 0)
    a, b, w = a[known], b[known], w[known]
    ok = w > 0
    adj = sp.coo_matrix(
        (np.r_[w[ok], w[ok]], (np.r_[a[ok], b[ok]], np.r_[b[ok], a[ok]])), shape=(n, n)
    ).tocsr()
    labels = np.asarray(directions, dtype=object)
    idx, keep = _neighbours(adj, n, config.knn_k)
    same = keep & (labels[idx] == labels[:, None]) if idx.size else keep
    voters = keep.sum(axis=1)
    agreement = np.where(voters > 0, same.sum(axis=1) / np.maximum(voters, 1), np.nan)
    sides = _side_margins(labels, a, b, w)
    judged = sides.pop("partners") >= config.min_neighbours
    score = _scores(sides["margin"], labels, judged)
    by_margin = judged & (sides["margin"] > 0) & (score > config.margin_z)
    by_paper = (voters >= config.min_neighbours) & (agreement < config.min_agreement)
    rule, doubt = config.rule, np.full(n, np.nan)
    if rule == "evidence":
        rule, doubt = _by_evidence(config, labels, pairs, graph, judged, sides)
    verdict = {
        "paper": by_paper,
        "margin": by_margin,
        "evidence": judged & (np.nan_to_num(doubt) > config.max_doubt),
    }[rule]
    ids = np.asarray(image_ids, dtype=object)
    return pd.DataFrame(
        {
            "image_id": image_ids,
            "direction": directions,
            "neighbour_directions": _lists(labels, idx, keep),
            "neighbours": _lists(ids, idx, keep),
            "agreement": agreement,
            "flagged": verdict,
            **sides,
            "score": score,
            "rule": rule,
            "doubt": doubt,
        }
    )


def _lists(values: np.ndarray, idx: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """Row i: ``values`` of its voting neighbours, in order (arrays, made in one pass)."""
    offsets = np.r_[0, np.cumsum(keep.sum(axis=1))]
    flat = values[idx[keep]] if keep.size else values[:0]
    out = np.empty(len(keep), dtype=object)
    out[:] = np.split(np.asarray(flat, dtype=object), offsets[1:-1]) if len(keep) else []
    return out


@dataclass(frozen=True)
class Judged:
    """The filter's verdicts (``suspicious.parquet``) and what its marker says of them."""

    frame: pd.DataFrame
    summary: dict[str, Any]


def label_noise(
    suspicious: pd.DataFrame, pairs: Pairs, graph: tuple[np.ndarray, np.ndarray, np.ndarray]
) -> dict[str, Any]:
    """The estimated share of wrong labels among the verified labelled pairs that no flagged
    photo touches (what split may write), from the photos' doubts (None: not judged by the
    evidence rule)."""
    a, b, _ = graph
    flagged = np.append(suspicious["flagged"].to_numpy(bool), True)  # -1: not judged
    doubt = np.append(suspicious["doubt"].to_numpy(float), np.nan)
    kept = _numbers(pairs, "verified", bool) & ~flagged[a] & ~flagged[b] & (a >= 0) & (b >= 0)
    judged = bool(np.isfinite(doubt).any())
    value = noise.estimate(doubt[a[kept]], doubt[b[kept]]) if judged else None
    return {"estimate": value, "pairs": int(kept.sum()), "rule": str(suspicious["rule"].iat[0])}


def write_suspicious(config: FilterConfig, scene: Scene, pairs: Pairs) -> Judged:
    """Judge every labelled image of the scene on its mined pairs; write ``suspicious.parquet``."""
    review = decisions.read(scene)
    images = decisions.apply_images(scene.read_images(), review)
    images = images[(images["status"] == "ok") & images["direction"].notna()]
    images = images.drop_duplicates("local_path")
    ids = images["image_id"].tolist()
    graph = edges(ids, pairs)
    suspicious = judge(ids, images["direction"].tolist(), pairs, config, graph)
    suspicious.loc[suspicious["image_id"].isin(review.kept), "flagged"] = False  # a person looked
    sure = suspicious["flagged"] & suspicious["image_id"].isin(scene.confirmed())
    if sure.any():  # category and geometry agree: out-voted by look-alikes, not wrong
        log.info(
            "kept %d images the filter would flag: category and geometry agree", int(sure.sum())
        )
        suspicious.loc[sure, "flagged"] = False
    suspicious["kept_by_geometry"] = sure
    table = pa.Table.from_pandas(
        suspicious, schema=schemas.SUSPICIOUS_WRITTEN, preserve_index=False
    )
    write_table(table, scene.suspicious)
    flagged = np.append(suspicious["flagged"].to_numpy(bool), False)  # position -1: not judged
    touching = int((flagged[graph[0]] | flagged[graph[1]]).sum())
    bad = int(flagged.sum())
    noisy = label_noise(suspicious, pairs, graph) if len(suspicious) else {"estimate": None}
    log.info(
        "flagged %d/%d images (%s rule); %s/%s pairs suspicious; wrong labels left, estimated: %s",
        bad,
        len(suspicious),
        suspicious["rule"].iat[0] if len(suspicious) else config.rule,
        f"{touching:,}",
        f"{len(pairs):,}",
        "-" if noisy["estimate"] is None else f"{noisy['estimate']:.1%}",
    )
    return Judged(suspicious, {"flagged_images": bad, "label_noise": noisy})
