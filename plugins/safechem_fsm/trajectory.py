"""Min-jerk joint-space motions between waypoints: their speed, duration, path and stepping.

A motion runs along a polyline of joint points (the current command, via points, the goal)
resampled to ``PATH_K + 1`` points evenly spaced in time-like length, with a min-jerk profile
along it. Its duration keeps every joint's peak speed under a fraction of its velocity limit
and the TCP's peak speed under a cap.
"""

from __future__ import annotations

import numpy as np

from safechem_core.layout import CONTROL_DT_S
from safechem_core.tasks import TaskSpec

from . import phases as ph
from .config import FsmConfig
from .state import PATH_K, EnvState


def min_jerk(s: np.ndarray) -> np.ndarray:
    """The min-jerk profile `10 s^3 - 15 s^4 + 6 s^5` of the phase `s` (clipped to [0, 1])."""
    s = np.clip(s, 0.0, 1.0)
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


def motion_speeds(
    config: FsmConfig, envs: EnvState, i: int, precise: bool, spec: TaskSpec | None
) -> tuple[float, float]:
    """(fraction of the joint velocity limits, peak TCP speed in m/s) of env `i`'s next motion.

    Precise phases use the precise fractions; setting a held object down (place, insert) is
    the slowest of all. Both are scaled by the env's `speed_scale` (the joint fraction never
    beyond 1).
    """
    base = config.precise_speed if precise else float(envs.style.speed[i])
    scale = float(envs.speed_scale[i])
    speed = min(1.0, base * scale)  # never beyond the limits
    name = ph.PHASES[envs.phase[i]]
    # setting a held object down (place, insert) is the slowest: a contact flicker while
    # it descends fast would look like a drop
    placing = name == "insert" or (
        name == "lower" and spec is not None and ph.sequence_key(spec) == "side_placed"
    )
    v_tcp = scale * (
        config.precise_tcp_speed_mps
        if placing
        else config.reach_tcp_speed_mps
        if precise
        else config.tcp_speed_mps
    )
    return speed, v_tcp


def start_motion(
    envs: EnvState,
    i: int,
    q_goal: np.ndarray,
    via: list[np.ndarray] | None,
    *,
    speed: float,
    tcp_speed_mps: float,
    dist_m: float,
    vmax: np.ndarray,
    min_motion_s: float,
) -> None:
    """Start env `i`'s min-jerk motion along the joint polyline q_cmd -> `via` -> `q_goal`.

    Its duration keeps every joint's peak speed under `speed` x `vmax` `(7,)` (over the
    polyline's length per joint), the peak TCP speed over the `dist_m` straight-line distance
    under `tcp_speed_mps`, and is at least `min_motion_s`.
    """
    points = np.array([envs.q_cmd[i], *(via or []), q_goal])
    seg = np.abs(np.diff(points, axis=0))  # (m, 7)
    lengths = np.max(seg / vmax, axis=1)  # time-like length of each segment
    cum = np.concatenate([[0.0], np.cumsum(lengths)])
    total = float(cum[-1])
    # resample the polyline to PATH_K + 1 points evenly spaced in `cum`
    u = np.linspace(0.0, 1.0, PATH_K + 1) * total
    if total > 0.0:
        path = np.stack([np.interp(u, cum, points[:, j]) for j in range(7)], axis=1)
    else:
        path = np.repeat(points[-1:], PATH_K + 1, axis=0)
    envs.path[i] = path
    # a min-jerk profile peaks at 1.875x its mean velocity
    joint_len = np.sum(seg, axis=0)
    t = 1.875 * max(float(np.max(joint_len / (speed * vmax))), dist_m / tcp_speed_mps)
    envs.q_from[i] = envs.q_cmd[i]
    envs.q_goal[i] = q_goal
    envs.motion_k[i] = 0.0
    envs.motion_n[i] = max(1.0, np.ceil(max(t, min_motion_s) / CONTROL_DT_S))


def step_motions(envs: EnvState, active: np.ndarray) -> None:
    """Advance the motion of the envs in `active` `(n,)` by one control step (sets q_cmd)."""
    k = np.where(active, np.minimum(envs.motion_k + 1.0, envs.motion_n), envs.motion_k)
    envs.motion_k = k
    u = min_jerk(k / envs.motion_n) * PATH_K  # position along the path, in segments
    j = np.minimum(np.floor(u).astype(np.int64), PATH_K - 1)
    frac = (u - j)[:, None]
    rows = np.arange(len(k))
    q = envs.path[rows, j] + frac * (envs.path[rows, j + 1] - envs.path[rows, j])
    envs.q_cmd = np.where(active[:, None], q, envs.q_cmd)
