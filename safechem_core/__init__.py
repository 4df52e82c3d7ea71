"""safechem-shield: an uncertainty-aware safety shield for learned manipulation policies.

Importing this package is cheap: torch, mujoco, pybullet, casadi and matplotlib are imported
only by the components that need them, when they are first created.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from . import logs as _logs
from .errors import (
    CalibrationError,
    CheckpointError,
    ConfigError,
    DatasetError,
    DependencyNotInstalled,
    PluginError,
    SafechemError,
    SimulationError,
    UnknownComponentError,
)
from .interfaces import (
    BackupController,
    BackupOutput,
    EstimatorOutput,
    SwitchDecision,
    Switcher,
    TaskEnv,
    TaskState,
    ThresholdCalibrator,
    UncertaintyEstimator,
)
from .plugins import available, create
from .schemas import Thresholds

__version__ = "0.1.0"

# a worker process follows the level of the command that started it (safechem_core.logs)
_logs.apply_level_from_env()

if TYPE_CHECKING:
    from .shield import Shield


def make_env(
    simulator: str, task: str, n_envs: int = 1, seed: int | None = None, **config: Any
) -> TaskEnv:
    """Build `n_envs` environments of `task` in a registered simulator.

    ``make_env("mujoco", "lift", n_envs=16, seed=0)``; extra keyword arguments go to the
    simulator's config model (see ``safechem-shield plugins``).
    """
    env = create("simulator", simulator, task=task, n_envs=n_envs, seed=seed, **config)
    return env


def __getattr__(name: str) -> Any:
    # lazy: the Shield and the gym view pull in more than the registry needs
    if name == "Shield":
        from .shield import Shield

        return Shield
    if name == "gym_env":
        from .gym_view import gym_env

        return gym_env
    raise AttributeError(f"module 'safechem_core' has no attribute {name!r}")


__all__ = [
    "BackupController",
    "BackupOutput",
    "CalibrationError",
    "CheckpointError",
    "ConfigError",
    "DatasetError",
    "DependencyNotInstalled",
    "EstimatorOutput",
    "PluginError",
    "SafechemError",
    "Shield",
    "SimulationError",
    "SwitchDecision",
    "Switcher",
    "TaskEnv",
    "TaskState",
    "ThresholdCalibrator",
    "Thresholds",
    "UncertaintyEstimator",
    "UnknownComponentError",
    "__version__",
    "available",
    "create",
    "make_env",
]
