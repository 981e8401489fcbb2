"""The evidence rule of the mislabel filter: how likely each photo is to be filed under the
wrong side, from everything its pairs say (docs/mine.md has the measurements that chose it).

1. **A pair's evidence, weighed per scene.** Each pair has its verified inliers and where they
   fall (``coverage`` and ``conflict``, :mod:`doppel_data.colmap.evidence`). A logistic
   regression, fitted on the scene's own labelled pairs (same side or not; no weights from
   elsewhere), turns them into a log-odds that the two photos show one surface. The labels
   it learns from are noisy (a misfile's pairs say the opposite), so it is fitted again
   without the pairs of the photos flagged so far, :data:`ROUNDS` times.
2. **A photo's evidence, summed.** For a photo filed under L, the log-likelihood ratio of
   "truly M" against "truly L" is the sum of its pairs' log-odds with M's photos minus the sum
   with L's (pairs with a third side say the same under both); M is the side that makes it
   largest. Sums, not means: twenty pairs that lean one way say more than two.
3. **A probability.** With the prior odds of a misfile (:data:`PRIOR_ODDS`), the ratio gives
   ``doubt``, the probability that the photo is misfiled. A photo is flagged when its doubt
   is above ``--max-doubt``.

The rule takes out photos, never pairs: a cross-side pair that looks like a same-side one
stays, with its label, since those hard negatives are what the dataset is for.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, fields

import numpy as np

log = logging.getLogger(__name__)

PRIOR_ODDS = 1 / 11  # one misfile in twelve photos: the prior odds of a photo being misfiled
ROUNDS = 3  # fits: each without the pairs of the photos the one before flagged
MIN_SIDE = 3  # a side with fewer photos: the scene is judged by the margin rule
FIT_PAIRS = 200_000  # a scene's pairs the regression is fitted on at most (a seeded sample)


@dataclass(frozen=True)
class Pairs:
    """What the rule reads of each pair: both images' positions among the judged photos (-1:
    not judged), verified inliers, whether it verified, and its evidence (NaN: none)."""

    a: np.ndarray
    b: np.ndarray
    inliers: np.ndarray
    verified: np.ndarray
    coverage: np.ndarray
    conflict: np.ndarray

    def take(self, rows: np.ndarray) -> Pairs:
        """The pairs of a boolean mask, every field cut alike."""
        return Pairs(*(getattr(self, f.name)[rows] for f in fields(self)))


def features(p: Pairs) -> np.ndarray:
    """One row per pair: log inliers, coverage, conflict, verified, and the first times the
    other two (a pair with many inliers all over its overlap is surer than one with few),
    each scaled to unit spread. Pairs that did not verify have no inliers and no coverage,
    and full conflict. Single precision, filled column by column: at 10M pairs the matrix is
    240 MB and nothing beside it."""
    v = p.verified
    x = np.empty((len(v), 6), np.float32)
    x[:, 0] = np.log1p(p.inliers) * v
    x[:, 1] = np.where(v, np.nan_to_num(p.coverage, nan=0.0), 0.0)
    x[:, 2] = np.where(v, np.nan_to_num(p.conflict, nan=1.0), 1.0)
    x[:, 3] = v
    x[:, 4] = x[:, 1] * x[:, 0]
    x[:, 5] = x[:, 2] * x[:, 0]
    for j in range(x.shape[1]):
        column = x[:, j]
        column -= column.mean(dtype=np.float64)
        column /= column.std(dtype=np.float64) + 1e-9
    return x


def _log_odds(x: np.ndarray, same: np.ndarray, keep: np.ndarray) -> np.ndarray | None:
    """Each pair's log-odds of one surface, fitted on the ``keep`` pairs (None: they hold one
    class only)."""
    from sklearn.linear_model import LogisticRegression

    rows = np.flatnonzero(keep)
    if len(rows) > FIT_PAIRS:
        rows = np.sort(np.random.default_rng(0).choice(rows, FIT_PAIRS, replace=False))
    if len(np.unique(same[rows])) < 2:
        return None
    model = LogisticRegression(class_weight="balanced", max_iter=500)
    model.fit(x[rows], same[rows])
    odds: np.ndarray = model.decision_function(x)
    return odds


def likelihood_ratios(
    codes: np.ndarray, k: int, a: np.ndarray, b: np.ndarray, odds: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Each photo's log-likelihood ratio of being truly another side than its own (side
    codes ``codes`` of ``k`` sides), and that side's code (-1: no other side)."""
    n = len(codes)
    both_a, both_b, both = np.r_[a, b], np.r_[b, a], np.r_[odds, odds]
    total = np.bincount(both_a * k + codes[both_b], weights=both, minlength=n * k).reshape(n, k)
    rows = np.arange(n)
    own = total[rows, codes]
    others = total.copy()
    others[rows, codes] = -np.inf
    best = others.argmax(axis=1)
    ratio = others[rows, best] - own
    if k < 2:
        return np.full(n, -np.inf), np.full(n, -1)
    return ratio, best


def doubts(
    labels: np.ndarray, pairs: Pairs, max_doubt: float
) -> tuple[np.ndarray, np.ndarray] | None:
    """Each photo's probability of being misfiled, and the side it more likely shows (code
    into ``np.unique(labels)``); None when the scene's pairs cannot be weighed (one side,
    or no pair across two, or a side of fewer than :data:`MIN_SIDE` photos: the pairs of a
    side's only photo are all the regression would learn "another side" from)."""
    names, codes, sizes = np.unique(labels.astype(str), return_inverse=True, return_counts=True)
    if len(names) < 2 or sizes.min() < MIN_SIDE:
        return None
    judged = pairs.take((pairs.a >= 0) & (pairs.b >= 0))
    a, b = judged.a, judged.b
    x = features(judged)
    same = (codes[a] == codes[b]).astype(int)
    keep = np.ones(len(a), bool)
    found = None
    for _ in range(ROUNDS):
        odds = _log_odds(x, same, keep)
        if odds is None:
            return found
        ratio, side = likelihood_ratios(codes, len(names), a, b, odds)
        doubt = 1 / (1 + np.exp(-np.clip(ratio + np.log(PRIOR_ODDS), -50, 50)))
        found = (doubt, side)
        out = np.flatnonzero(doubt > max_doubt)
        keep = ~(np.isin(a, out) | np.isin(b, out))
    return found


EVIDENCE = ("coverage", "conflict")  # the pairs.parquet columns the rule needs
