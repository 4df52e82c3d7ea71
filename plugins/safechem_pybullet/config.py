"""The PyBullet simulator's config model (importable without pybullet)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from safechem_core.layout import CONTROL_DT_S
from safechem_core.schemas import SimulatorConfig


class PybulletConfig(SimulatorConfig):
    """Settings of the ``pybullet`` simulator (plus `SimulatorConfig`'s task, n_envs, seed ...).

    The control rate is the method's 50 Hz; `timestep_s` must divide the control period
    (0.02 s) exactly: the env runs ``0.02 / timestep_s`` ``stepSimulation`` calls per control
    step. Every env has its own DIRECT physics client (no GUI, no GPU).
    """

    timestep_s: float = Field(
        0.001,
        gt=0.0,
        le=CONTROL_DT_S,
        description="physics step (s); 1 ms: at 2 ms the 70 N top grasp presses the vial "
        "~5 mm into its support and some insertions fail",
    )
    rate_limit: bool = Field(
        True,
        description="move each joint target at most its velocity limit x 0.02 s per control "
        "step, braking before the command band's ends (BatchedTaskEnv, as for MuJoCo)",
    )
    solver_iterations: int = Field(
        50, ge=1, le=1000, description="PyBullet numSolverIterations per physics step"
    )
    render_width: int = Field(480, ge=16, le=4096, description="frame width of render() (px)")
    render_height: int = Field(360, ge=16, le=4096, description="frame height of render() (px)")
    camera: Literal["overview", "side"] = Field(
        "overview", description="viewpoint of render() (the same as MuJoCo's cameras)"
    )

    @model_validator(mode="after")
    def _divides_control_period(self) -> PybulletConfig:
        from safechem_core.tasks.batched_env import control_substeps

        control_substeps(self.timestep_s)
        return self

    @property
    def substeps(self) -> int:
        """Physics steps per control step."""
        return round(CONTROL_DT_S / self.timestep_s)
