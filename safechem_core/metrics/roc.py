"""Episode-level ROC: positives are failed episodes, the score is a detector's episode score.

Ties are handled as scikit-learn's `roc_curve` / `roc_auc_score` handle them (one ROC point per
distinct score; AUROC is the Mann-Whitney probability that a random failure scores above a
random success, ties counting one half), so the two agree to rounding.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError


@dataclass(frozen=True)
class RocCurve:
    """An empirical ROC curve.

    Attributes:
        fpr, tpr: `(K,)` false- and true-positive rates, from (0, 0) to (1, 1).
        thresholds: `(K,)` the score at or above which an episode counts as detected at each
            point (`inf` for the first point, where nothing is detected).
    """

    fpr: np.ndarray
    tpr: np.ndarray
    thresholds: np.ndarray


def _check(labels: np.ndarray, scores: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    y = np.asarray(labels, dtype=bool).ravel()
    s = np.asarray(scores, dtype=np.float64).ravel()
    if y.shape != s.shape:
        raise ConfigError(
            f"labels have {y.size} episodes but scores {s.size}. Fix: one score per episode."
        )
    if np.isnan(s).any():
        raise ConfigError("an episode score is NaN. Fix: score every episode with a number.")
    return y, s


def roc_curve(labels: np.ndarray, scores: np.ndarray) -> RocCurve | None:
    """The ROC of `scores` `(E,)` for `labels` `(E,)` (True: failed); None without both classes."""
    y, s = _check(labels, scores)
    n_pos, n_neg = int(y.sum()), int((~y).sum())
    if n_pos == 0 or n_neg == 0:
        return None
    order = np.argsort(-s, kind="stable")
    s_sorted, y_sorted = s[order], y[order]
    # the last index of each run of equal scores: one ROC point per distinct score
    distinct = np.flatnonzero(np.diff(s_sorted) != 0)
    ends = np.concatenate([distinct, [s.size - 1]])
    tps = np.cumsum(y_sorted)[ends]
    fps = (ends + 1) - tps
    tpr = np.concatenate([[0.0], tps / n_pos])
    fpr = np.concatenate([[0.0], fps / n_neg])
    thresholds = np.concatenate([[np.inf], s_sorted[ends]])
    return RocCurve(fpr=fpr, tpr=tpr, thresholds=thresholds)


def auroc(labels: np.ndarray, scores: np.ndarray) -> float | None:
    """Area under the ROC curve (Mann-Whitney U / (n_pos n_neg)); None without both classes."""
    y, s = _check(labels, scores)
    pos, neg = s[y], s[~y]
    if pos.size == 0 or neg.size == 0:
        return None
    # average ranks of the pooled scores (ties share their mean rank)
    pooled = np.concatenate([pos, neg])
    order = np.argsort(pooled, kind="stable")
    ranks = np.empty(pooled.size)
    sorted_vals = pooled[order]
    start = 0
    while start < pooled.size:
        stop = start
        while stop + 1 < pooled.size and sorted_vals[stop + 1] == sorted_vals[start]:
            stop += 1
        ranks[order[start : stop + 1]] = 0.5 * (start + stop) + 1.0
        start = stop + 1
    u = ranks[: pos.size].sum() - pos.size * (pos.size + 1) / 2.0
    return float(u / (pos.size * neg.size))


def tpr_at_fpr(curve: RocCurve | None, max_fpr: float) -> float | None:
    """The highest TPR among the curve's points with FPR <= `max_fpr` (no interpolation)."""
    if not 0.0 <= max_fpr <= 1.0:
        raise ConfigError(f"max_fpr={max_fpr} must be in [0, 1]")
    if curve is None:
        return None
    ok = curve.fpr <= max_fpr + 1e-12
    return float(curve.tpr[ok].max())
