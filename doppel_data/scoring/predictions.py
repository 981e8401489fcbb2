"""A model's predictions, in the forms users have them, matched to the pairs of a set: every
problem one line (exit 2) before anything is written.

- CSV or parquet with ``pair_id,score``, or ``image_a,image_b,score`` (image ids, either order
  of a pair);
- ``.npy``: a 1-D array of scores in the order of ``--order``, an export's
  ``pairs_metadata/<set>_pairs.npy`` whose rows begin with the two image paths as the
  official layout names them (``<scene>/[flip_]images/<file>``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from doppel_data.errors import UsageError
from doppel_data.publish.manifest import image_name


@dataclass(frozen=True)
class Scores:
    """One model's score per pair of the set (NaN: no prediction), and what it came from."""

    name: str
    path: Path
    score: np.ndarray
    missing: int


def read(
    path: Path, pairs: pd.DataFrame, order: Path | None, allow_missing: bool, name: str
) -> Scores:
    """``path``'s scores aligned with ``pairs`` (the set's rows), checked."""
    if not path.is_file():
        raise UsageError(f"--predictions {path}: no such file")
    keyed = _from_npy(path, pairs, order) if path.suffix == ".npy" else _from_table(path, pairs)
    score = keyed.reindex(pairs["pair_id"]).to_numpy(float)
    missing = int(np.isnan(score).sum())
    if missing and not allow_missing:
        example = pairs["pair_id"].iloc[int(np.flatnonzero(np.isnan(score))[0])]
        raise UsageError(
            f"--predictions {path}: {missing:,} of the set's {len(pairs):,} pairs have no "
            f"prediction (for example {example}); --allow-missing scores the rest"
        )
    return Scores(name, path, score, missing)


def _from_table(path: Path, pairs: pd.DataFrame) -> pd.Series:
    try:
        df = pd.read_parquet(path) if path.suffix == ".parquet" else pd.read_csv(path)
    except (ValueError, OSError, pd.errors.ParserError) as e:
        raise UsageError(f"--predictions {path}: not a CSV or parquet table ({e})") from None
    if "score" not in df:
        raise UsageError(
            f"--predictions {path}: no score column (pair_id,score or image_a,image_b,score)"
        )
    scores = pd.to_numeric(df["score"], errors="coerce").to_numpy(float)
    _finite(path, scores)
    if "pair_id" in df:
        ids = df["pair_id"].astype(str).to_numpy()
    elif {"image_a", "image_b"} <= set(df.columns):
        by_images = _by_images(pairs)
        keys = [_pair_key(a, b) for a, b in zip(df["image_a"], df["image_b"], strict=True)]
        unknown = [k for k in keys if k not in by_images]
        if unknown:
            raise UsageError(
                f"--predictions {path}: {len(unknown):,} image pairs are not in the set (for "
                f"example {unknown[0][0]} {unknown[0][1]})"
            )
        ids = np.array([by_images[k] for k in keys], dtype=object)
    else:
        raise UsageError(
            f"--predictions {path}: give pair_id,score or image_a,image_b,score columns"
        )
    known = set(pairs["pair_id"])
    unknown_ids = [i for i in ids if i not in known]
    if unknown_ids:
        raise UsageError(
            f"--predictions {path}: {len(unknown_ids):,} pair ids are not in the set (for "
            f"example {unknown_ids[0]})"
        )
    return _one_each(path, pd.Series(scores, index=ids))


def _from_npy(path: Path, pairs: pd.DataFrame, order: Path | None) -> pd.Series:
    if order is None:
        raise UsageError(f"--predictions {path}: a .npy needs --order (the pairs list it follows)")
    if not order.is_file():
        raise UsageError(f"--order {order}: no such file")
    try:
        scores = np.load(path, allow_pickle=False)
        rows = np.load(order, allow_pickle=True)
    except (ValueError, OSError) as e:
        raise UsageError(f"--predictions {path} / --order {order}: not read ({e})") from None
    if scores.ndim == 2 and scores.shape[1] == 1:
        scores = scores[:, 0]  # a column of scores, as a model's output often is
    scores = np.asarray(scores, dtype=float)
    if scores.ndim != 1 or rows.ndim != 2 or rows.shape[1] < 2:
        raise UsageError(f"--predictions {path}: a 1-D array of scores, and --order a pairs list")
    if len(scores) != len(rows):
        raise UsageError(
            f"--predictions {path}: {len(scores):,} scores, but --order {order} lists "
            f"{len(rows):,} pairs"
        )
    _finite(path, scores)
    by_names = {
        (image_name(pa, ia), image_name(pb, ib)): pid
        for pid, pa, ia, pb, ib in pairs[
            ["pair_id", "path_a", "image_a", "path_b", "image_b"]
        ].itertuples(index=False, name=None)
    }
    ids = []
    for k, row in enumerate(rows):
        pid = by_names.get((str(row[0]), str(row[1])))
        if pid is None:
            raise UsageError(
                f"--order {order}: row {k} ({row[0]} {row[1]}) is not a pair of the set"
            )
        ids.append(pid)
    return _one_each(path, pd.Series(scores, index=ids))


def _finite(path: Path, scores: np.ndarray) -> None:
    bad = ~np.isfinite(scores)
    if bad.any():
        raise UsageError(
            f"--predictions {path}: {int(bad.sum()):,} scores are not finite numbers (NaN, "
            f"infinite or not a number; the first at row {int(np.flatnonzero(bad)[0])})"
        )


def _one_each(path: Path, scores: pd.Series) -> pd.Series:
    """One score a pair: a pair given twice with one score is kept once; with two, refused."""
    dup = scores.index.duplicated(keep=False)
    if dup.any():
        spread = scores[dup].groupby(level=0).nunique()
        twice = spread[spread > 1]
        if len(twice):
            raise UsageError(
                f"--predictions {path}: {len(twice):,} pairs are predicted twice with "
                f"different scores (for example {twice.index[0]})"
            )
        scores = scores[~scores.index.duplicated(keep="first")]
    return scores


def _pair_key(a: object, b: object) -> tuple[str, str]:
    a, b = str(a), str(b)
    return (a, b) if a <= b else (b, a)


def _by_images(pairs: pd.DataFrame) -> dict[tuple[str, str], str]:
    return {
        _pair_key(a, b): pid
        for pid, a, b in pairs[["pair_id", "image_a", "image_b"]].itertuples(index=False, name=None)
    }
