"""Reference doubles: a kinematic toy task, a toy ensemble and a toy backup, without physics.

They let the whole Shield loop (estimator -> switcher -> backup) and the pipeline run in seconds
on any machine, and they show plugin authors the smallest complete implementation of each
interface. The core registers them (simulator, estimator and backup ``toy``; estimator
``toy-risky``) like any other component; the conformance kit re-exports them from
`safechem_core.testing` for the tests of third-party plugins. numpy and pydantic only.
"""

from __future__ import annotations

from .backup import ToyBackup
from .estimator import ToyEstimator, ToyEstimatorConfig
from .risky import RiskyToyConfig, RiskyToyEstimator
from .task import ToyTaskConfig, ToyTaskEnv, toy_expert

__all__ = [
    "RiskyToyConfig",
    "RiskyToyEstimator",
    "ToyBackup",
    "ToyEstimator",
    "ToyEstimatorConfig",
    "ToyTaskConfig",
    "ToyTaskEnv",
    "toy_expert",
]
