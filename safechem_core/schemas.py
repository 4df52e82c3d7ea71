"""Pydantic models for the core's configs and records (exported to spec/schemas/).

Plugins own their config models; they subclass the bases here where one exists
(`SimulatorConfig`). Every model forbids unknown keys, so a typo is an error.

This module holds the components' configs (simulator, switchers, calibrators, envelope,
Shield) and the registry's `Registration`. It also re-exports, so that every import keeps
working, the model base and its readers (`StrictModel`, `load_model`, `validate_model`,
`format_validation_error`: `safechem_core.schema_base`) and the thresholds record with what it
is bound to (`Thresholds`, `EstimatorIdentity`, `FalseAlarmBound`, `THETA_MAX`,
`THETA_RANGE_FACTOR`: `safechem_core.thresholds`).
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, model_validator

from .layout import CONTROL_DT_S
from .progress import DEFAULT_MIN_PROGRESS_M
from .schema_base import StrictModel, format_validation_error, load_model, validate_model
from .thresholds import (
    THETA_MAX,
    THETA_RANGE_FACTOR,
    EstimatorIdentity,
    FalseAlarmBound,
    Thresholds,
)

__all__ = [
    "DEFAULT_BACKUP_BUDGET_S",
    "DEFAULT_BUDGET_S",
    "FR3_JOINT_ACC_LIMIT_RAD_S2",
    "KINDS",
    "THETA_MAX",
    "THETA_RANGE_FACTOR",
    "CalibratorConfig",
    "CombinedSwitcherConfig",
    "ConformalCalibratorConfig",
    "EmptyConfig",
    "EnvelopeConfig",
    "EstimatorIdentity",
    "FalseAlarmBound",
    "Kind",
    "ProgressSwitcherConfig",
    "Registration",
    "ShieldConfig",
    "SimulatorConfig",
    "StrictModel",
    "SwitcherConfig",
    "SwitcherRef",
    "Thresholds",
    "format_validation_error",
    "load_model",
    "validate_model",
]

Kind = Literal["simulator", "estimator", "calibrator", "switcher", "backup"]
KINDS: tuple[str, ...] = ("simulator", "estimator", "calibrator", "switcher", "backup")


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
