"""Ensemble variance: the paper's per-component epistemic uncertainty (Eq. 2)."""

from __future__ import annotations

import numpy as np


def ensemble_variance(member_actions: np.ndarray) -> np.ndarray:
    """sigma2[e, i] = mean over members m of (a[m, e, i] - mean_m a[m, e, i])^2.

    Args:
        member_actions: `(M, n_envs, A)` every member's action.

    Returns:
        `(n_envs, A)` float64 variance (the population variance over members; zeros for M = 1).
    """
    a = np.asarray(member_actions, dtype=np.float64)
    if a.ndim != 3:
        raise ValueError(
            f"member_actions must have shape (M, n_envs, A); got shape {a.shape}. "
            "Fix: stack the members' (n_envs, A) actions along a new first axis."
        )
    if a.shape[0] == 0:
        raise ValueError("member_actions has no members (M = 0); an ensemble needs M >= 1")
    mean = a.mean(axis=0)
    return np.mean(np.square(a - mean), axis=0)
