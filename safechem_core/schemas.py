"""Pydantic models for the core's configs and records (exported to spec/schemas/).

Plugins own their config models; they subclass the bases here where one exists
(`SimulatorConfig`). Every model forbids unknown keys, so a typo is an error.
"""

from __future__ import annotations

import itertools
import json
import logging
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    ValidationError,
    field_validator,
    model_validator,
)

from .errors import CheckpointError, ConfigError
from .layout import CONTROL_DT_S
from .progress import DEFAULT_MIN_PROGRESS_M

Kind = Literal["simulator", "estimator", "calibrator", "switcher", "backup"]
KINDS: tuple[str, ...] = ("simulator", "estimator", "calibrator", "switcher", "backup")


class StrictModel(BaseModel):
    """Base of every SDK model: unknown keys are an error."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)


class EmptyConfig(StrictModel):
    """The config of a component that takes no settings."""


class SimulatorConfig(StrictModel):
    """Fields every simulator accepts; a simulator plugin's config subclasses this."""

    task: str = Field(description="task name, e.g. 'lift', 'pick_place', 'insertion'")
    n_envs: int = Field(1, ge=1, le=4096, description="number of parallel environments")
    seed: int | None = Field(None, ge=0, description="seed of the SDK's episode generator")
    max_episode_steps: int | None = Field(
        None, ge=1, description="truncate after this many control steps (None: the task's own)"
    )


class SwitcherConfig(StrictModel):
    """The peak-window switcher's settings (paper: w = 10, n_peaks = 8, more than two)."""

    window: int = Field(10, ge=0, le=10_000, description="w: the window holds w + 1 steps")
    n_peaks: int = Field(8, ge=1, description="crossings inside the window that flag a component")
    min_components: int = Field(
        3, ge=1, description="flagged components at one step that trigger the switch"
    )
    latch: bool = Field(True, description="stay switched until reset (the conservative default)")
    burn_in: int = Field(
        0,
        ge=0,
        description="steps at the start of each episode whose sigma2 counts as below threshold "
        "(the step-0 artifact: the members start from a zero recurrent state and disagree "
        "most at the first steps)",
    )

    @model_validator(mode="after")
    def _peaks_fit_window(self) -> SwitcherConfig:
        if self.n_peaks > self.window + 1:
            raise ValueError(
                f"n_peaks={self.n_peaks} can never be reached in a window of {self.window + 1} "
                f"steps (window={self.window}); choose n_peaks <= window + 1"
            )
        return self


class ProgressSwitcherConfig(StrictModel):
    """The ``progress`` switcher's settings: hand over when the task stops making progress."""

    stall_s: float = Field(
        3.0, gt=0.0, description="seconds without progress that trigger the switch (50 Hz steps)"
    )
    min_progress_m: float = Field(
        DEFAULT_MIN_PROGRESS_M,
        gt=0.0,
        description="a step makes progress when the task potential drops this much (m) below "
        "its record (> 0: with 0 a robot standing still would count as progressing)",
    )
    latch: bool = Field(True, description="stay switched until reset (the conservative default)")


class SwitcherRef(StrictModel):
    """One registered switcher and its config (a child of a combining switcher)."""

    name: str = Field(description="the registered switcher's name, e.g. 'peak-window'")
    config: dict[str, Any] = Field(
        default_factory=dict, description="its config fields (validated by its own model)"
    )


def _default_children() -> list[SwitcherRef]:
    return [SwitcherRef(name="peak-window"), SwitcherRef(name="progress")]


class CombinedSwitcherConfig(StrictModel):
    """The ``any-of`` / ``all-of`` switchers' settings: the children and the latch."""

    switchers: list[SwitcherRef] = Field(
        default_factory=_default_children,
        min_length=1,
        description="the registered switchers combined (default: peak-window and progress)",
    )
    latch: bool = Field(True, description="stay switched until reset (the conservative default)")


class CalibratorConfig(StrictModel):
    """The KDE calibrator's settings."""

    method: Literal["exact", "binned"] = Field(
        "exact", description="'exact' root-finds the KDE CDF; 'binned' uses linear binning + FFT"
    )
    n_bins: int = Field(4096, ge=64, le=1 << 22, description="grid size for method='binned'")


class ConformalCalibratorConfig(StrictModel):
    """The ``conformal`` calibrator's settings (split conformal on successful episodes)."""

    fit_fraction: float = Field(
        0.5,
        gt=0.0,
        lt=1.0,
        description="share of the episodes that set the per-component scales; the rest score",
    )
    min_components: int = Field(
        3, ge=1, description="the switcher's min_components the false-alarm bound is stated for"
    )
    window: int | None = Field(
        10,
        ge=0,
        description="the bound holds for peak-window switchers with window <= this (steps); "
        "None: for any window (whole-episode maxima, more conservative)",
    )
    burn_in: int = Field(0, ge=0, description="steps at each episode's start left out")
    scale_quantile: float = Field(
        0.99,
        gt=0.0,
        le=1.0,
        description="s_i is this quantile of component i's positive sigma2 in the fitting part",
    )
    seed: int = Field(0, ge=0, description="seeds the split of the episodes")


class FalseAlarmBound(StrictModel):
    """The finite-sample false-alarm statement a calibrator's thresholds support.

    For a fresh nominal (successful) episode exchangeable with the calibration episodes, the
    probability that a peak-window switcher with ``n_peaks >= 1``, ``min_components`` equal to
    the one here, ``window <= window`` (any window when None) and ``burn_in >=`` the one here
    fires anywhere in the episode, at the thresholds of quantile q, is at most ``alpha[q]``
    (split conformal prediction; `safechem_core.calibration.conformal`).
    """

    alpha: list[float] = Field(description="per quantile q: the bound alpha = 1 - q")
    min_components: int = Field(ge=1, description="the switcher's min_components it holds for")
    window: int | None = Field(
        ge=0, description="it holds for windows up to this (steps); None: for any window"
    )
    burn_in: int = Field(ge=0, description="it holds for switchers with at least this burn_in")
    n_fit_episodes: int = Field(ge=1, description="episodes that set the per-component scales")
    n_conformal_episodes: int = Field(
        ge=1, description="episodes whose scores set tau (n in the bound)"
    )
    tau: list[float] = Field(description="per quantile: the conformal quantile of the scores")
    scales: list[float] = Field(description="per component: the scale s_i; theta = tau * s_i")
    statement: str = Field(description="the statement in words")


_log = logging.getLogger("safechem.thresholds")

#: no sigma2 of actions inside the envelope can reach this (rad^2: a 60 rad spread between
#: members); a theta above it only ever disables the shield, so it is refused
THETA_MAX = 1e3
#: theta more than this factor above the largest (or below the smallest) positive calibration
#: sample was not made from those samples (a hand edit, a unit slip)
THETA_RANGE_FACTOR = 1e3


class EstimatorIdentity(StrictModel):
    """What thresholds are bound to: the estimator exactly as it produced the variances.

    Each field changes sigma2, so thresholds calibrated for one identity are meaningless for
    another; `Thresholds.check_checkpoint` names the fields that differ. `key()` is the string
    form older files stored in ``checkpoint_hash`` (content hash plus suffixes), so those files
    still bind.
    """

    content_hash: str = Field(min_length=1, description="the checkpoint file's content hash")
    members: int = Field(ge=1, description="members used (the first k)")
    n_members_total: int = Field(ge=1, description="members the checkpoint holds")
    precision: str = Field("float32", description="inference precision of the weights")
    action_mode: str = Field("best_mode", description="how a member's action is read")
    hidden_reset: int | None = Field(
        description="steps between recurrent-state resets (None: never)"
    )
    seq_length: int | None = Field(
        None, description="the training sequence length (the default hidden_reset)"
    )
    features: str | None = Field(None, description="the observation features the members read")
    chunk_decay: float | None = Field(
        None, description="temporal ensembling of action chunks (None: one action per step)"
    )

    @model_validator(mode="after")
    def _members_fit(self) -> EstimatorIdentity:
        if self.members > self.n_members_total:
            raise ValueError(
                f"members={self.members} exceeds n_members_total={self.n_members_total}"
            )
        return self

    def key(self) -> str:
        """The legacy ``checkpoint_hash`` string: content hash + ``+members=k`` etc."""
        suffix = "" if self.members == self.n_members_total else f"+members={self.members}"
        suffix += "+mixture_mean" if self.action_mode == "mixture_mean" else ""
        suffix += "" if self.precision == "float32" else f"+{self.precision}"
        if self.hidden_reset != self.seq_length:
            suffix += f"+hidden_reset={self.hidden_reset or 'never'}"
        if self.chunk_decay is not None:
            suffix += f"+chunk_decay={self.chunk_decay:g}"
        return self.content_hash + suffix

    def differences(self, other: EstimatorIdentity) -> list[str]:
        """``"field: mine vs other"`` for every field that differs."""
        return [
            f"{name}: {getattr(self, name)!r} vs {getattr(other, name)!r}"
            for name in type(self).model_fields
            if getattr(self, name) != getattr(other, name)
        ]


class Thresholds(StrictModel):
    """Calibrated thresholds theta[q, i] for the monitored action components.

    Bound to the estimator it was calibrated on (`estimator`, the structured identity, and
    `checkpoint_hash`, its string key); the Shield refuses a mismatch, and a bound estimator
    refuses unbound thresholds unless `allow_unbound` was called (logged). `calibrator` names
    the calibrator that made it; `bandwidths` is the KDE's (None for a calibrator without
    one); `false_alarm`, where present, is the finite-sample statement the thresholds support;
    `sample_range`, where present, is the range of the positive calibration samples, and a
    theta orders of magnitude outside it is refused.
    """

    schema_version: Literal[1] = 1
    quantiles: list[float] = Field(min_length=1, description="q values, increasing, in (0, 1)")
    components: list[int] = Field(
        min_length=1, description="indices of the monitored action components"
    )
    theta: list[list[float]] = Field(description="theta[q][i]: one row per quantile")
    bandwidths: list[float] | None = Field(
        None, description="KDE bandwidth per component (variance units); None: not a KDE"
    )
    n_samples: list[int] = Field(
        description="samples used per component (kde: the non-zero sigma2; conformal: the "
        "positive sigma2 of the fitting episodes, which set the scales)"
    )
    calibrator: str = Field("kde", description="the registered calibrator that made the record")
    method: str = Field(
        "exact", description="how the quantiles were computed (kde: 'exact' or 'binned')"
    )
    checkpoint_hash: str | None = Field(None, description="hash of the estimator checkpoint")
    window: int | None = Field(None, ge=0, description="calibrated window w, if a grid was run")
    n_peaks: int | None = Field(None, ge=1, description="calibrated n_peaks, if a grid was run")
    false_alarm: FalseAlarmBound | None = Field(
        None, description="the false-alarm statement the thresholds support, if any"
    )
    estimator: EstimatorIdentity | None = Field(
        None, description="the structured identity of the estimator (None: older files)"
    )
    sample_range: list[list[float]] | None = Field(
        None,
        description="per component [min, max] of the positive calibration samples (None: "
        "not recorded); theta must lie within a factor THETA_RANGE_FACTOR of it",
    )
    _unbound_reason: str | None = PrivateAttr(None)

    @field_validator("quantiles")
    @classmethod
    def _quantiles_valid(cls, v: list[float]) -> list[float]:
        for q in v:
            if not 0.0 < q < 1.0:
                raise ValueError(f"quantile {q} is outside (0, 1)")
        if any(b <= a for a, b in itertools.pairwise(v)):
            raise ValueError(f"quantiles {v} must be strictly increasing")
        return v

    @model_validator(mode="after")
    def _shapes_agree(self) -> Thresholds:
        n_q, n_a = len(self.quantiles), len(self.components)
        if len(self.theta) != n_q or any(len(row) != n_a for row in self.theta):
            raise ValueError(
                f"theta must be {n_q} rows (one per quantile) of {n_a} values (one per "
                f"component); got {[len(r) for r in self.theta]}"
            )
        for name in ("bandwidths", "n_samples"):
            value = getattr(self, name)
            if value is not None and len(value) != n_a:
                raise ValueError(f"{name} must have {n_a} entries (one per component)")
        fa = self.false_alarm
        if fa is not None:
            if len(fa.alpha) != n_q or len(fa.tau) != n_q:
                raise ValueError(f"false_alarm.alpha and .tau must have {n_q} entries (quantiles)")
            if len(fa.scales) != n_a:
                raise ValueError(f"false_alarm.scales must have {n_a} entries (one per component)")
        for row in self.theta:
            if not all(np.isfinite(row)) or any(t < 0 for t in row):
                raise ValueError(f"theta values must be finite and >= 0; got {row}")
        self._check_theta_range()
        if self.estimator is not None:
            key = self.estimator.key()
            if self.checkpoint_hash is None:
                self.__dict__["checkpoint_hash"] = key  # no re-validation loop
            elif self.checkpoint_hash != key:
                raise ValueError(
                    f"checkpoint_hash {self.checkpoint_hash!r} disagrees with the estimator "
                    f"identity (key {key!r}). Fix: drop checkpoint_hash or recalibrate."
                )
        return self

    def _check_theta_range(self) -> None:
        """Refuse theta that cannot have come from the calibration samples (why: theta = 1e300
        is a valid float and silently disables the shield)."""
        ranges = self.sample_range
        if ranges is not None and len(ranges) != len(self.components):
            raise ValueError(
                f"sample_range must have {len(self.components)} [min, max] pairs (one per "
                f"component); got {len(ranges)}"
            )
        for r, q in enumerate(self.quantiles):
            for i, comp in enumerate(self.components):
                t = self.theta[r][i]
                where = f"theta[{r}][{i}] (q={q}, component {comp}) = {t:g}"
                if t > THETA_MAX:
                    raise ValueError(
                        f"{where} is above {THETA_MAX:g}, a variance no action inside the "
                        "envelope can reach: the shield would never switch. Fix: recalibrate "
                        "(safechem-shield calibrate) instead of editing theta."
                    )
                if ranges is None:
                    continue
                lo, hi = ranges[i]
                if not (np.isfinite(lo) and np.isfinite(hi) and 0 <= lo <= hi):
                    raise ValueError(f"sample_range[{i}] = {ranges[i]} must be 0 <= min <= max")
                if t > hi * THETA_RANGE_FACTOR or (lo > 0 and t < lo / THETA_RANGE_FACTOR):
                    raise ValueError(
                        f"{where} lies orders of magnitude outside its calibration samples "
                        f"[{lo:g}, {hi:g}] (allowed: a factor {THETA_RANGE_FACTOR:g}). Fix: "
                        "recalibrate on rollouts of this estimator instead of editing theta."
                    )

    def theta_for(self, q: float) -> np.ndarray:
        """`(A,)` thresholds for quantile `q` (which must be one of `quantiles`)."""
        for i, qq in enumerate(self.quantiles):
            if abs(qq - q) < 1e-12:
                return np.asarray(self.theta[i], dtype=np.float64)
        raise ConfigError(
            f"quantile q={q} was not calibrated; this thresholds record has {self.quantiles}. "
            "Fix: pick one of those or recalibrate with it."
        )

    @property
    def bound(self) -> bool:
        """Whether the record names the estimator it was calibrated for."""
        return self.checkpoint_hash is not None

    def allow_unbound(self, reason: str) -> Thresholds:
        """A copy that a bound estimator accepts although it names no estimator.

        The explicit override for thresholds calibrated outside the pipeline; every use is
        logged (logger ``safechem.thresholds``, WARNING) with `reason`.
        """
        if not reason or not reason.strip():
            raise ConfigError(
                "allow_unbound(reason=''): say why these unbound thresholds fit the estimator "
                "(it is logged). Fix: pass a reason, or recalibrate on its rollouts."
            )
        out = self.model_copy()
        out._unbound_reason = reason.strip()
        return out

    def check_checkpoint(
        self,
        estimator: str | EstimatorIdentity | None,
        *,
        allow_unbound: str | None = None,
    ) -> None:
        """Raise `CheckpointError` unless these thresholds belong to `estimator`.

        Args:
            estimator: the estimator's `EstimatorIdentity`, or its string key
                (``checkpoint_hash``), or None for an estimator that names no checkpoint.
            allow_unbound: a reason to accept unbound thresholds (logged); the same as
                `allow_unbound()` on the record.
        """
        if isinstance(estimator, EstimatorIdentity):
            ident: EstimatorIdentity | None = estimator
            key: str | None = estimator.key()
        else:
            ident, key = None, estimator or None
        if key is None:
            return  # an estimator without identity (toy doubles, a user's own policy)
        if not self.bound:
            reason = allow_unbound or self._unbound_reason
            if reason:
                _log.warning(
                    "unbound thresholds accepted for estimator %s (override: %s)", key, reason
                )
                return
            raise CheckpointError(
                f"these thresholds name no estimator (checkpoint_hash: null) but the estimator "
                f"is {key[:24]}...; they may come from another ensemble, which would make the "
                "shield meaningless. Fix: recalibrate on rollouts of this estimator "
                "(safechem-shield calibrate ROLLOUTS.hdf5 records it), pass "
                "--checkpoint-hash to calibrate, or accept them explicitly with "
                "Thresholds.allow_unbound(reason) (logged)."
            )
        if ident is not None and self.estimator is not None:
            diff = self.estimator.differences(ident)
            if diff:
                raise CheckpointError(
                    "thresholds were calibrated for another estimator ("
                    + "; ".join(f"{d} (thresholds vs estimator)" for d in diff)
                    + "); its variances differ, so theta would be meaningless. Fix: "
                    "recalibrate on rollouts of this estimator or load it as calibrated."
                )
            return
        if self.checkpoint_hash != key:
            mine = self.checkpoint_hash or ""
            raise CheckpointError(
                f"thresholds were calibrated for checkpoint {mine} but this estimator is "
                f"{key} (the suffixes name members, action mode, precision, hidden reset); "
                "thresholds from another ensemble would be meaningless. Fix: recalibrate on "
                "rollouts of this checkpoint (safechem-shield calibrate)."
            )

    @classmethod
    def load(cls, path: str | Path) -> Thresholds:
        """Read and validate a thresholds JSON file."""
        return load_model(cls, path)

    def save(self, path: str | Path) -> None:
        """Write atomically as JSON."""
        from .atomic import write_json

        write_json(path, self.model_dump(mode="json"))


class Registration(StrictModel):
    """One component a plugin registered (a row of `safechem-shield plugins`)."""

    kind: str
    name: str
    factory: str = Field(description="'module:attr', imported on first use")
    plugin: str
    distribution: str | None = None
    version: str | None = None
    description: str = ""
    hint: str | None = Field(None, description="what to install when the factory fails")
    status: Literal["ok", "error"] = "ok"
    error: str | None = None


#: the FR3 joint acceleration limit, rad/s^2, every joint (Franka's "Robot and interface
#: specifications", FR3 joint-space limits table); the FP3 description carries no acceleration
FR3_JOINT_ACC_LIMIT_RAD_S2 = 10.0


class EnvelopeConfig(StrictModel):
    """The envelope's settings: the last gate before a command leaves the Shield (spec/ENVELOPE.md).

    The limits themselves are the robot's (its description); these fields only say which robot
    and how much margin. The defaults were checked against the in-tree FSM backup in MuJoCo and
    PyBullet and the demonstrator in MuJoCo (docs/envelope.md): they command at most 0.91 x the
    velocity limits, 47 rad/s^2 and 0.09 s of servo lead.
    """

    robot: str | None = Field(
        None,
        description="'fp3' (the shipped description), 'toy' (the reference doubles' kinematic "
        "toy) or a path to a robot description TOML; None: the robot the backup declares "
        "(BackupController.robot, 'fp3' unless it says otherwise)",
    )
    position_margin_rad: float | None = Field(
        None,
        ge=0.0,
        le=0.2,
        description="commands stay this far inside the joint limits (rad); None: the "
        "description's joint_limit_margin (0.03 rad on the FP3)",
    )
    velocity_scale: float = Field(
        1.0,
        gt=0.0,
        le=1.0,
        description="fraction of the joint velocity limits a command may move per control "
        "period (from the previous command)",
    )
    tracking_lag_s: float = Field(
        0.15,
        ge=0.0,
        le=1.0,
        description="how far a position target may lead the measured joints, in seconds at "
        "the velocity limit, on top of one period (the FP3 servo's kv / kp = 0.1 s lag, plus "
        "half again: the demonstrator leads by up to 0.09 s)",
    )
    acceleration_limit_rad_s2: float = Field(
        FR3_JOINT_ACC_LIMIT_RAD_S2,
        gt=0.0,
        description="joint acceleration limit (rad/s^2), FR3 datasheet value",
    )
    acceleration_scale: float = Field(
        7.0,
        gt=0.0,
        le=20.0,
        description="multiple of the acceleration limit the command sequence may show (the "
        "servo smooths the target; the FSM backup's min-jerk commands reach 2x the limit, the "
        "demonstrator the learned policies imitate 4.7x)",
    )
    gripper_saturation_m: float = Field(
        0.005,
        ge=0.0,
        le=0.02,
        description="a learned gripper width at most this far outside 0..0.08 m is saturated "
        "to the range (recorded), not a fault: a regressed 'fully open' lands a hair above "
        "0.08 m (measured: 0.0802 m from the quick ensemble); farther outside is a fault",
    )
    sensor_tolerance_rad: float = Field(
        0.05,
        ge=0.0,
        le=0.5,
        description="a measured joint may lie this far outside the joint limits (rad), and a "
        "measured gripper width this far outside 0..0.08 m (m), before it is implausible",
    )
    sensor_velocity_slack: float = Field(
        1.0,
        ge=0.0,
        le=10.0,
        description="a measured joint may move (1 + slack) x its velocity limit per period "
        "before the reading is implausible",
    )


#: default time budget of each component call (s): 5 control periods of 20 ms, the bridge
#: receiver's hold timeout: a call slower than that is one the robot would hold through anyway.
#: One period would be the real-time figure; on a shared machine in simulation it turns CPU
#: contention into spurious faults (a robot deployment sets tighter budgets).
DEFAULT_BUDGET_S = 5 * CONTROL_DT_S
#: the backup's default (s): 50 periods. It plans (IK) when it enters a phase, for every env that
#: enters it at once; an overrun holds the env for the rest of the episode, so in simulation the
#: default must only catch a hang, not a slow plan (a robot deployment sets it below a period)
DEFAULT_BACKUP_BUDGET_S = 50 * CONTROL_DT_S


class ShieldConfig(StrictModel):
    """Runtime settings of the `Shield`."""

    quantile: float = Field(0.95, gt=0.0, lt=1.0, description="which theta_q to use")
    components: list[int] | None = Field(
        None, description="monitored action components (default: the thresholds' components)"
    )
    step_budget_s: float | None = Field(
        DEFAULT_BUDGET_S,
        gt=0.0,
        description="estimator time budget per step (s; default 5 control periods = the bridge "
        "receiver's hold timeout); an overrun hands over. None: no watchdog (never on a robot)",
    )
    backup_budget_s: float | None = Field(
        DEFAULT_BACKUP_BUDGET_S,
        gt=0.0,
        description="backup time budget per step (s; default 50 control periods: the FSM's "
        "IK planning for a batch of envs takes that long on a loaded machine); an overrun "
        "holds. None: no watchdog (never on a robot)",
    )
    first_call_budget_s: float = Field(
        1.0,
        gt=0.0,
        description="budget of each component's first call after reset(n_envs) (s): lazy "
        "initialisation (allocations, kernel selection) happens there",
    )
    disabled: bool = Field(False, description="never switch (the ensemble-alone baseline)")
    allow_unbound_thresholds: str | None = Field(
        None,
        description="a reason to accept thresholds that name no estimator (logged as a "
        "warning); None: a bound estimator refuses them",
    )
    envelope: EnvelopeConfig = Field(
        default_factory=EnvelopeConfig, description="the envelope every command passes"
    )


def load_model(model: type[StrictModel], path: str | Path) -> Any:
    """Read a JSON file into `model`, with errors that name the file and the field."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{p}: file not found. Fix: check the path.") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"{p}: not a UTF-8 text file (byte {exc.start}); it is corrupted or not JSON. "
            "Fix: regenerate it."
        ) from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read ({exc})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(
            f"{p}: not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg}); the file "
            "may be truncated or hand-edited. Fix: regenerate it."
        ) from None
    return validate_model(model, data, source=str(p))


def validate_model(model: type[StrictModel], data: Any, *, source: str = "config") -> Any:
    """`model.model_validate(data)` with a `ConfigError` naming each bad field and its value."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc, source=source, model=model)) from None


def format_validation_error(
    exc: ValidationError, *, source: str, model: type[BaseModel] | None = None
) -> str:
    """One readable paragraph per pydantic error: where, what value, what is expected."""
    name = model.__name__ if model is not None else exc.title
    lines = [f"{source}: invalid {name} ({exc.error_count()} problem(s)):"]
    for err in exc.errors():
        loc = ".".join(str(part) for part in err["loc"]) or "(top level)"
        value = err.get("input")
        shown = repr(value)
        if len(shown) > 80:
            shown = shown[:77] + "..."
        hint = ""
        if err["type"] == "missing":
            lines.append(f"  - field {loc!r} is missing. Fix: add this field.")
            continue
        if err["type"] == "extra_forbidden":
            known = sorted(model.model_fields) if model is not None else []
            hint = f" Fix: remove it or use one of {known}."
        lines.append(f"  - field {loc!r} = {shown}: {err['msg']}.{hint}")
    return "\n".join(lines)
