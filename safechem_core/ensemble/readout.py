"""How the ensemble's members' gripper widths become one command (`gripper_vote_m`)."""

from __future__ import annotations

import numpy as np

from ..layout import GRIPPER_OPEN_M


def gripper_vote(widths: np.ndarray, cut_m: float) -> np.ndarray:
    """The gripper command `(n_envs,)` from the members' widths `(M, n_envs)` (m).

    A member votes 'open' when its width is above `cut_m`. With more than half the votes the
    command is the open width (`GRIPPER_OPEN_M`), else the mean width of the members voting
    closed. The opening and closing of a grasp are decisions, and averaging them gives a width
    between the two that neither opens nor holds on purpose.
    """
    w = np.asarray(widths, dtype=np.float64)
    open_vote = w > cut_m
    n_open = open_vote.sum(axis=0)
    n_closed = w.shape[0] - n_open
    closed_mean = np.where(open_vote, 0.0, w).sum(axis=0) / np.maximum(n_closed, 1)
    return np.where(2 * n_open > w.shape[0], GRIPPER_OPEN_M, closed_mean)
