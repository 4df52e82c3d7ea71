"""The MuJoCo simulator's config model (importable without mujoco)."""

from __future__ import annotations

from pydantic import Field, model_validator

from safechem_core.layout import CONTROL_DT_S
from safechem_core.schemas import SimulatorConfig

#: physics step (s). 1 ms, not 2: the wrist joints' servos (kp 2,000 N·m/rad, kv 200 N·m·s/rad,
#: 12 N·m torque limit, joint 7's inertia ~0.085 kg·m² with its armature) chatter at 2 ms
#: whenever the torque saturates. A clamped force steps as an explicit one would, and one step of
#: 12 N·m changes the velocity (h · τmax / I ≈ 0.28 rad/s) by more than the band in which the
#: servo is unsaturated (2 τmax / kv = 0.12 rad/s), so the force flips between +12 and −12 N·m
#: every step and joint 7's velocity reading was off by up to 0.2 rad/s in ~8 % of the control
#: steps of a pick_place rollout. At 1 ms the readings agree with a 0.25 ms reference to
#: 0.008 rad/s (and PyBullet's, which runs at 1 ms too); `tests/mujoco/test_servo_step.py`.
DEFAULT_TIMESTEP_S = 0.001


class MujocoConfig(SimulatorConfig):
    """Settings of the ``mujoco`` simulator (plus `SimulatorConfig`'s task, n_envs, seed ...).

    The control rate is the method's 50 Hz; `timestep_s` must divide the control period
    (0.02 s) exactly: the env runs ``0.02 / timestep_s`` physics steps per control step.
    """

    timestep_s: float = Field(
        DEFAULT_TIMESTEP_S,
        gt=0.0,
        le=CONTROL_DT_S,
        description="physics step (s); at 2 ms the wrist servos chatter when their torque "
        "saturates (joint velocity readings off by up to 0.2 rad/s), 10 ms let a vial tip out",
    )
    rate_limit: bool = Field(
        True,
        description="move each joint target at most its velocity limit x 0.02 s per control "
        "step (as libfranka's rate limiter does for joint-position commands)",
    )
    render_width: int = Field(480, ge=16, le=4096, description="frame width of render() (px)")
    render_height: int = Field(360, ge=16, le=4096, description="frame height of render() (px)")
    camera: str = Field("overview", description="camera of render(): 'overview' or 'side'")

    @model_validator(mode="after")
    def _divides_control_period(self) -> MujocoConfig:
        ratio = CONTROL_DT_S / self.timestep_s
        if abs(ratio - round(ratio)) > 1e-9:
            raise ValueError(
                f"timestep_s={self.timestep_s} does not divide the 0.02 s control period; "
                "choose e.g. 0.002, 0.001 or 0.004"
            )
        return self

    @property
    def substeps(self) -> int:
        """Physics steps per control step."""
        return round(CONTROL_DT_S / self.timestep_s)
