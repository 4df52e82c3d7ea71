"""The MuJoCo simulator's config model (importable without mujoco)."""

from __future__ import annotations

from pydantic import Field, model_validator

from safechem_core.layout import CONTROL_DT_S
from safechem_core.schemas import SimulatorConfig


class MujocoConfig(SimulatorConfig):
    """Settings of the ``mujoco`` simulator (plus `SimulatorConfig`'s task, n_envs, seed ...).

    The control rate is the method's 50 Hz; `timestep_s` must divide the control period
    (0.02 s) exactly: the env runs ``0.02 / timestep_s`` physics steps per control step.
    """

    timestep_s: float = Field(
        0.002,
        gt=0.0,
        le=CONTROL_DT_S,
        description="physics step (s); 2 ms holds light glassware, 10 ms let a vial tip out",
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
