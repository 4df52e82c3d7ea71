"""The envelope: the last gate before any command leaves the Shield (spec/ENVELOPE.md).

Simplex-style: it reads only the robot description, the measured joints and the commands that
already passed; it never reads the learned side's confidence. Per env and per control period
(`layout.CONTROL_DT_S`), a command ``a = (q_target (7) rad, gripper width m)`` passes when:

* **position**: ``lower + margin <= q_target <= upper - margin`` (the description's limits);
* **gripper**: ``0 <= width <= 0.08`` m (Franka Hand, both fingers at 0.04 m);
* **velocity**: ``|q_target - previous command| <= v_max * dt`` (after a reset: from the
  measured joints);
* **reach**: ``|q_target - q_measured| <= v_max * (dt + tracking_lag_s)``: a position target
  may lead the arm by the servo's tracking lag, not more;
* **acceleration**: ``|q_target - 2 prev + prev2| <= acc_max * dt^2`` once two commands exist.

`check` judges a learned command (any failure is a fault), `clamp` bounds a backup command
into the intersection of the boxes, `hold` builds the safe state, `verify` is the final gate,
`measure` checks the sensors before anything uses them. The state (previous commands, last
plausible reading, the hold target) is per env; `reset` clears it at episode boundaries.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ConfigError
from .layout import ACTION_DIM, CONTROL_DT_S, GRIPPER, GRIPPER_OPEN_M, JOINT_POS, JOINT_VEL
from .layout import N_JOINTS as NJ
from .schemas import EnvelopeConfig

__all__ = ["Envelope", "EnvelopeLimits", "Measurement", "real_array", "resolve_limits"]

#: a measured gripper width may lie this far outside 0..0.08 m (finger encoders, m)
GRIPPER_SENSOR_TOL_M = 0.005
#: float slack of the comparisons, so a command exactly on a bound passes (rad)
_EPS = 1e-9
#: dtype kinds that carry real numbers: bool, signed / unsigned int, float
_REAL_KINDS = "biuf"


def real_array(value: Any, name: str, shape: tuple[int | None, ...]) -> tuple[np.ndarray, str]:
    """`value` as a float64 array of `shape` (None: any size), or a reason it is not one.

    Complex values are refused, never cast (numpy would drop the imaginary part silently);
    object, string and other non-numeric dtypes are refused too.
    """
    if not isinstance(value, np.ndarray):
        return np.empty(0), f"{name} is a {type(value).__name__}, not a numpy array"
    if value.dtype.kind not in _REAL_KINDS:
        what = "complex" if value.dtype.kind == "c" else "non-numeric"
        return np.empty(0), f"{name} has {what} dtype {value.dtype} (expected real numbers)"
    if value.ndim != len(shape) or any(
        s is not None and s != got for s, got in zip(shape, value.shape)
    ):
        want = tuple("any" if s is None else s for s in shape)
        return np.empty(0), f"{name} has shape {value.shape}, expected {want}"
    return value.astype(np.float64, copy=False), ""


@dataclass(frozen=True)
class EnvelopeLimits:
    """The numbers the envelope enforces (all `(7,)` arrays in rad, rad/s, rad/s^2).

    Attributes:
        robot: the robot they come from.
        lower, upper: commandable joint range (the joint limits minus the margin).
        joint_lower, joint_upper: the joint limits themselves (what a sensor may read).
        velocity: per-period velocity bound of a command (scaled); None: unbounded (the toy,
            whose simulator moves at its own rate whatever the target).
        acceleration: acceleration bound of the command sequence (scaled); None: unbounded.
        sensor_speed: fastest plausible measured joint speed; None: not checked.
        lead_s: dt + tracking lag: how far (in seconds at `velocity`) a target may lead.
        sensor_tol: how far outside the joint limits a reading may lie (rad).
        home: the description's home pose (the hold of last resort, never sent to a robot).
        gripper_max: widest gripper opening (m).
        dt: the control period (s).
    """

    robot: str
    lower: np.ndarray
    upper: np.ndarray
    joint_lower: np.ndarray
    joint_upper: np.ndarray
    velocity: np.ndarray | None
    acceleration: np.ndarray | None
    sensor_speed: np.ndarray | None
    lead_s: float
    sensor_tol: float
    home: np.ndarray
    gripper_max: float = GRIPPER_OPEN_M
    dt: float = CONTROL_DT_S


def resolve_limits(config: EnvelopeConfig, declared: str = "fp3") -> EnvelopeLimits:
    """The limits for `config.robot` (or, when it is None, the robot the backup declares).

    Raises:
        ConfigError: the robot is unknown, its description does not load, or the margin
            leaves no commandable range.
    """
    robot = config.robot or declared
    if robot == "toy":
        return _toy_limits(config)
    from .robot import load_description

    try:
        d = load_description(None if robot == "fp3" else Path(robot))
    except ConfigError as exc:
        raise ConfigError(
            f"envelope.robot={robot!r}: {exc} Fix: use 'fp3', 'toy' or a robot description TOML."
        ) from None
    margin = (
        d.joint_limit_margin if config.position_margin_rad is None else config.position_margin_rad
    )
    lo, hi = np.asarray(d.joint_lower), np.asarray(d.joint_upper)
    if np.any(lo + margin >= hi - margin):
        raise ConfigError(
            f"envelope.position_margin_rad={margin} leaves no commandable range on robot "
            f"{robot!r} (narrowest joint spans {float(np.min(hi - lo)):.4f} rad). Fix: a smaller "
            "margin."
        )
    v = np.asarray(d.joint_vel_limit)
    acc = np.full(NJ, config.acceleration_limit_rad_s2 * config.acceleration_scale)
    return EnvelopeLimits(
        robot=robot,
        lower=lo + margin,
        upper=hi - margin,
        joint_lower=lo,
        joint_upper=hi,
        velocity=v * config.velocity_scale,
        acceleration=acc,
        sensor_speed=v * (1.0 + config.sensor_velocity_slack),
        lead_s=CONTROL_DT_S + config.tracking_lag_s,
        sensor_tol=config.sensor_tolerance_rad,
        home=np.asarray(d.home, dtype=np.float64),
        gripper_max=d.fingers.max_width,
    )


def _toy_limits(config: EnvelopeConfig) -> EnvelopeLimits:
    # The toy robot of safechem_core.toy: +-TOY_LIMIT on every joint; its simulator
    # rate-limits the joints itself, so its commands are far targets and carry no velocity,
    # reach or acceleration bound here (the FP3 envelope is the one that matters on a robot).
    from .toy.task import TOY_LIMIT

    margin = config.position_margin_rad or 0.0
    lo, hi = np.full(NJ, -TOY_LIMIT), np.full(NJ, TOY_LIMIT)
    return EnvelopeLimits(
        robot="toy",
        lower=lo + margin,
        upper=hi - margin,
        joint_lower=lo,
        joint_upper=hi,
        velocity=None,
        acceleration=None,
        sensor_speed=None,
        lead_s=CONTROL_DT_S + config.tracking_lag_s,
        sensor_tol=config.sensor_tolerance_rad,
        home=np.zeros(NJ),
    )


@dataclass
class Measurement:
    """The sensor readings of one step, checked.

    Attributes:
        q: `(n, 7)` measured joints (rad), NaN where unknown.
        width: `(n,)` measured gripper width (m), NaN where unknown.
        ok: `(n,)` the reading is finite, inside the limits (with tolerance) and did not jump
            faster than the velocity limit allows.
        reason: per env, why the reading is implausible (None where ok).
    """

    q: np.ndarray
    width: np.ndarray
    ok: np.ndarray
    reason: list[str | None]


def _reading(state: Any, obs: np.ndarray | None, n: int) -> tuple[np.ndarray, np.ndarray, str]:
    """`(q (n, 7), width (n,))` from the state, or from the observation when the state is bad."""
    q, why = real_array(getattr(state, "joint_pos", None), "state.joint_pos", (n, NJ))
    fingers, why_f = real_array(getattr(state, "finger_pos", None), "state.finger_pos", (n, 2))
    qd, why_v = real_array(getattr(state, "joint_vel", None), "state.joint_vel", (n, NJ))
    if not why and not why_f:
        q = q.copy()
        if not why_v:
            q[~np.all(np.isfinite(qd), axis=1)] = np.nan  # a NaN speed poisons the reading
        return q, fingers.sum(axis=1), ""
    if obs is not None and obs.shape == (n, 29):
        q = obs[:, JOINT_POS].copy()
        q[~np.all(np.isfinite(obs[:, JOINT_VEL]), axis=1)] = np.nan
        return q, obs[:, GRIPPER].sum(axis=1), ""
    return np.full((n, NJ), np.nan), np.full(n, np.nan), why or why_f


class Envelope:
    """The per-env state and rules of the envelope (module docstring; spec/ENVELOPE.md).

    Args:
        limits: what to enforce (`resolve_limits`).
        n_envs: batch size.
    """

    def __init__(self, limits: EnvelopeLimits, n_envs: int = 1) -> None:
        self.limits = limits
        self.n_envs = 0
        self.reset(n_envs)

    def reset(self, n_envs: int | None = None, mask: np.ndarray | None = None) -> None:
        """Forget the previous commands, readings and hold targets (all envs or `mask`)."""
        if n_envs is not None:
            self.n_envs = n_envs
            self._prev = np.full((n_envs, ACTION_DIM), np.nan)  # last command that passed
            self._prev2 = np.full((n_envs, NJ), np.nan)  # the one before
            self._q_last = np.full((n_envs, NJ), np.nan)  # last plausible reading
            self._q_age = np.ones(n_envs)  # periods since that reading
            self._hold_target = np.full((n_envs, ACTION_DIM), np.nan)
            return
        m = np.ones(self.n_envs, bool) if mask is None else np.asarray(mask, dtype=bool)
        for arr in (self._prev, self._prev2, self._q_last, self._hold_target):
            arr[m] = np.nan
        self._q_age[m] = 1.0

    @property
    def previous(self) -> np.ndarray:
        """`(n, 8)` the last command of each env that passed (NaN before the first)."""
        return self._prev.copy()

    # -- sensors ----------------------------------------------------------------------------

    def measure(
        self, obs: np.ndarray | None, state: Any, n: int, *, track: bool = True
    ) -> Measurement:
        """Read and check the joints and the gripper for `n` envs (never raises).

        `track` False: a one-off reading (no jump check, no state kept), for a step whose
        batch size does not match the envelope's.
        """
        lim = self.limits
        q, width, why = _reading(state, obs, n)
        reason: list[str | None] = [None] * n
        finite = np.all(np.isfinite(q), axis=1) & np.isfinite(width)
        tol = lim.sensor_tol
        with np.errstate(invalid="ignore"):
            in_range = np.all((q >= lim.joint_lower - tol) & (q <= lim.joint_upper + tol), axis=1)
            in_range &= (width >= -GRIPPER_SENSOR_TOL_M) & (
                width <= lim.gripper_max + GRIPPER_SENSOR_TOL_M
            )
            jump = np.zeros(n, bool)
            if track and lim.sensor_speed is not None and n == self.n_envs:
                step = np.abs(q - self._q_last)
                bound = lim.sensor_speed * lim.dt * self._q_age[:, None] + tol
                jump = np.any(step > bound, axis=1)  # False where q_last is NaN
        ok = finite & in_range & ~jump
        for i in np.flatnonzero(~ok):
            if why:
                reason[i] = f"no usable joint reading ({why})"
            elif not finite[i]:
                reason[i] = "joint or gripper reading is NaN or inf"
            elif not in_range[i]:
                shown = ", ".join(f"{x:.4g}" for x in q[i])
                reason[i] = (
                    f"joint reading [{shown}] rad / gripper {width[i]:.4g} m outside the "
                    "robot's limits"
                )
            else:
                reason[i] = "joint reading jumped faster than the velocity limit allows"
        if track and n == self.n_envs:
            self._q_last[ok] = q[ok]
            self._q_age[ok] = 1.0
            self._q_age[~ok] += 1.0
        return Measurement(q, width, ok, reason)

    # -- the boxes ----------------------------------------------------------------------------

    def _boxes(self, meas: Measurement) -> list[tuple[str, np.ndarray, np.ndarray]]:
        """`(rule, lo (n, 7), hi (n, 7))` per rule, widest (inf) where a rule has no reference."""
        lim, n = self.limits, meas.q.shape[0]
        inf = np.full((n, NJ), np.inf)
        boxes = [
            ("position", np.broadcast_to(lim.lower, (n, NJ)), np.broadcast_to(lim.upper, (n, NJ)))
        ]
        q = np.where(meas.ok[:, None], meas.q, np.nan)
        prev = self._prev[:, :NJ] if n == self.n_envs else np.full((n, NJ), np.nan)
        ref = np.where(np.isfinite(prev), prev, q)
        if lim.velocity is not None:
            d = lim.velocity * lim.dt
            boxes.append(("velocity", _lo(ref - d, inf), _hi(ref + d, inf)))
            r = lim.velocity * lim.lead_s
            boxes.append(("reach", _lo(q - r, inf), _hi(q + r, inf)))
        if lim.acceleration is not None and n == self.n_envs:
            centre = 2.0 * prev - self._prev2
            d = lim.acceleration * lim.dt**2
            boxes.append(("acceleration", _lo(centre - d, inf), _hi(centre + d, inf)))
        return boxes

    def check(self, action: np.ndarray, meas: Measurement, rows: np.ndarray) -> list[str | None]:
        """Per env in `rows`: None when `action` passes every rule, else the violated limit."""
        out: list[str | None] = [None] * action.shape[0]
        rows = np.asarray(rows, bool)
        bad_finite = ~np.all(np.isfinite(action), axis=1)
        w = action[:, NJ]
        with np.errstate(invalid="ignore"):
            bad_grip = ~((w >= -_EPS) & (w <= self.limits.gripper_max + _EPS))
        boxes = self._boxes(meas)
        for i in np.flatnonzero(rows):
            if bad_finite[i]:
                out[i] = "non-finite command (NaN or inf)"
            elif bad_grip[i]:
                out[i] = (
                    f"gripper limit: width {w[i]:.4g} m outside [0, {self.limits.gripper_max}] m"
                )
            else:
                out[i] = _first_violation(action[i, :NJ], boxes, int(i))
        return out

    def clamp(
        self, action: np.ndarray, meas: Measurement, rows: np.ndarray
    ) -> tuple[np.ndarray, list[str | None]]:
        """Bound the finite commands of `rows` into the rules' boxes; say what was clamped.

        The boxes are intersected in priority order (position, velocity, reach, acceleration);
        a rule whose box does not meet the others' (e.g. the arm was pushed away from the last
        command) is left out for that env, so the result always satisfies position and
        velocity.
        """
        notes = self.check(action, meas, rows)
        boxes = self._boxes(meas)
        lo, hi = boxes[0][1].copy(), boxes[0][2].copy()
        for _, b_lo, b_hi in boxes[1:]:
            new_lo, new_hi = np.maximum(lo, b_lo), np.minimum(hi, b_hi)
            meets = np.all(new_lo <= new_hi, axis=1)
            lo[meets], hi[meets] = new_lo[meets], new_hi[meets]
        out = action.copy()
        r = np.asarray(rows, bool)
        out[r, :NJ] = np.clip(action[r, :NJ], lo[r], hi[r])
        out[r, NJ] = np.clip(action[r, NJ], 0.0, self.limits.gripper_max)
        return out, notes

    def hold(self, meas: Measurement, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The safe state of `rows`: `(action (n, 8), valid (n,))`.

        The target is fixed when an env enters the hold: its measured joints where they are
        plausible, else its last command that passed; the gripper keeps its last passed
        command (a grasp stays closed), else the measured width, else 0 (closed: it cannot
        drop what it holds). The command moves to the target within the velocity bound of
        the previous command. `valid` is False where no reference exists at all (no
        plausible reading and no command yet): the action is then the home pose, which must
        not be sent to a robot (the bridge sender refuses it).
        """
        lim, n = self.limits, meas.q.shape[0]
        rows = np.asarray(rows, bool)
        own = n == self.n_envs
        prev = self._prev if own else np.full((n, ACTION_DIM), np.nan)
        target = self._hold_target if own else np.full((n, ACTION_DIM), np.nan)
        fresh = rows & ~np.all(np.isfinite(target), axis=1)
        for i in np.flatnonzero(fresh):
            joints = meas.q[i] if meas.ok[i] else prev[i, :NJ]
            grip = prev[i, NJ] if np.isfinite(prev[i, NJ]) else meas.width[i] if meas.ok[i] else 0.0
            target[i, :NJ] = np.clip(joints, lim.lower, lim.upper)  # NaN stays NaN
            target[i, NJ] = np.clip(grip, 0.0, lim.gripper_max)
        valid = np.all(np.isfinite(target), axis=1)
        action = np.where(valid[:, None], target, 0.0)
        action[~valid, :NJ] = lim.home
        if lim.velocity is not None:
            d = lim.velocity * lim.dt
            moving = valid & np.all(np.isfinite(prev[:, :NJ]), axis=1)
            action[moving, :NJ] = np.clip(
                action[moving, :NJ], prev[moving, :NJ] - d, prev[moving, :NJ] + d
            )
        return action, valid & rows | ~rows

    def verify(self, action: np.ndarray, meas: Measurement) -> list[str | None]:
        """The final gate: position, gripper and velocity for every row (None: passes)."""
        out: list[str | None] = []
        boxes = self._boxes(meas)[:2]
        w = action[:, NJ]
        for i in range(action.shape[0]):
            if not np.all(np.isfinite(action[i])):
                out.append("non-finite command (NaN or inf)")
            elif not -_EPS <= w[i] <= self.limits.gripper_max + _EPS:
                out.append(f"gripper limit: width {w[i]:.4g} m")
            else:
                out.append(_first_violation(action[i, :NJ], boxes, i))
        return out

    def commit(self, action: np.ndarray, valid: np.ndarray, holding: np.ndarray) -> None:
        """Record the commands that left (`valid` rows) and end the holds that are over."""
        v = np.asarray(valid, bool)
        self._prev2[v] = self._prev[v, :NJ]
        self._prev[v] = action[v]
        self._hold_target[~np.asarray(holding, bool)] = np.nan


def _lo(values: np.ndarray, inf: np.ndarray) -> np.ndarray:
    return np.where(np.isfinite(values), values, -inf)


def _hi(values: np.ndarray, inf: np.ndarray) -> np.ndarray:
    return np.where(np.isfinite(values), values, inf)


def _first_violation(
    q: np.ndarray, boxes: list[tuple[str, np.ndarray, np.ndarray]], i: int
) -> str | None:
    for name, lo, hi in boxes:
        bad = (q < lo[i] - _EPS) | (q > hi[i] + _EPS)
        if bad.any():
            j = int(np.flatnonzero(bad)[0])
            return (
                f"{name} limit: joint {j + 1} target {q[j]:.6g} rad outside "
                f"[{lo[i, j]:.6g}, {hi[i, j]:.6g}] rad"
            )
    return None
