"""The core's own components, registered through the same hook as any third-party plugin."""

from __future__ import annotations

from .ensemble.config import BcRnnEnsembleConfig  # torch-free
from .hookspecs import RegisterFn, hookimpl
from .policies.config import PolicyEnsembleConfig, SampledPolicyConfig  # torch-free
from .schemas import (
    CalibratorConfig,
    CombinedSwitcherConfig,
    ConformalCalibratorConfig,
    EmptyConfig,
    ProgressSwitcherConfig,
    SwitcherConfig,
)


@hookimpl
def safechem_register(register: RegisterFn) -> None:
    _register_detectors(register)
    _register_estimators(register)
    _register_toys(register)


def _register_detectors(register: RegisterFn) -> None:
    """The calibrators and the switchers."""
    register(
        kind="calibrator",
        name="kde",
        factory="safechem_core.calibration:KdeCalibrator.from_config",
        config=CalibratorConfig,
        description="Gaussian KDE (Scott's bandwidth) quantile thresholds per component",
    )
    register(
        kind="calibrator",
        name="conformal",
        factory="safechem_core.calibration:ConformalCalibrator",
        config=ConformalCalibratorConfig,
        description="split-conformal thresholds on successful episodes, with a false-alarm bound",
    )
    register(
        kind="switcher",
        name="peak-window",
        factory="safechem_core.switching:PeakWindowSwitcher.from_config",
        config=SwitcherConfig,
        description="sliding-window peak detector; switch when >= min_components are flagged",
    )
    register(
        kind="switcher",
        name="progress",
        factory="safechem_core.switching:ProgressSwitcher",
        config=ProgressSwitcherConfig,
        description="progress timeout: switch when the task potential stalls for stall_s",
    )
    register(
        kind="switcher",
        name="any-of",
        factory="safechem_core.switching:AnyOfSwitcher",
        config=CombinedSwitcherConfig,
        description="switch when any of the listed switchers votes to (union of alarms)",
    )
    register(
        kind="switcher",
        name="all-of",
        factory="safechem_core.switching:AllOfSwitcher",
        config=CombinedSwitcherConfig,
        description="switch when all of the listed switchers vote to at the same step",
    )


def _register_estimators(register: RegisterFn) -> None:
    """The learned ensemble and the adapters for a user's own policies."""
    register(
        kind="estimator",
        name="bc-rnn-ensemble",
        factory="safechem_core.ensemble.estimator:BcRnnEnsemble.from_config",
        config=BcRnnEnsembleConfig,
        description="ensemble of robomimic BC-RNN-GMM policies, batched over members and envs",
        hint="pip install 'safechem-shield[torch]'",
    )
    register(
        kind="estimator",
        name="policy-ensemble",
        factory="safechem_core.policies:PolicyEnsemble.from_config",
        config=PolicyEnsembleConfig,
        description="your M policies (callables, torch modules, LeRobot-shaped) as an ensemble",
    )
    register(
        kind="estimator",
        name="sampled-policy",
        factory="safechem_core.policies:SampledPolicy.from_config",
        config=SampledPolicyConfig,
        description="your one stochastic policy sampled K times per step, per-env streams",
    )


def _register_toys(register: RegisterFn) -> None:
    """The reference doubles (`safechem_core.toy`): the whole loop without a physics engine."""
    # numpy + pydantic only; each toy's constructor takes its config model
    from .toy.estimator import ToyEstimatorConfig
    from .toy.risky import RiskyToyConfig
    from .toy.task import ToyTaskConfig

    toy = "reference double without physics (safechem_core.toy)"
    register(
        kind="simulator",
        name="toy",
        factory="safechem_core.toy.task:ToyTaskEnv",
        config=ToyTaskConfig,
        description=f"kinematic carry task; {toy}",
    )
    register(
        kind="estimator",
        name="toy",
        factory="safechem_core.toy.estimator:ToyEstimator",
        config=ToyEstimatorConfig,
        description=f"scripted expert + member offsets; {toy}",
    )
    register(
        kind="backup",
        name="toy",
        factory="safechem_core.toy.backup:ToyBackup",
        config=EmptyConfig,
        description=f"state-inferred phases for the toy task; {toy}",
    )
    register(
        kind="estimator",
        name="toy-risky",
        factory="safechem_core.toy.risky:RiskyToyEstimator",
        config=RiskyToyConfig,
        description=f"toy ensemble that drops in a seeded share of episodes; {toy}",
    )
