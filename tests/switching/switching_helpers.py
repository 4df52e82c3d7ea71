"""Helpers for the switcher tests: observations with a given task potential."""

from __future__ import annotations

import numpy as np

from safechem_core.layout import GOAL_POS, OBJECT_POS, OBS_DIM, TCP_POS


def obs_with_potential(p: np.ndarray) -> np.ndarray:
    """`(...)` potentials (m) -> `(..., 29)` observations whose task potential is `p`."""
    obs = np.zeros((*np.shape(p), OBS_DIM))
    obs[..., OBJECT_POS.start] = p  # TCP on the object, the goal at the origin
    obs[..., TCP_POS.start] = p
    obs[..., GOAL_POS] = 0.0
    return obs


def random_potential(rng: np.random.Generator, horizon: int, n_envs: int) -> np.ndarray:
    """Walks that progress, stall, back off and hit NaN, with drops near min_progress_m."""
    steps = rng.choice([0.0, 0.0, -0.004, -0.005, -0.006, -0.02, 0.01], size=(horizon, n_envs))
    p = 1.0 + np.cumsum(steps, axis=0)
    p[rng.random(p.shape) < 0.03] = np.nan
    return p
