"""The plugin module the ``safechem`` entry point names: one hook, two registrations."""

from __future__ import annotations

from safechem_core.hookspecs import RegisterFn, hookimpl

from .config import HysteresisConfig, SplitQuantileConfig


@hookimpl
def safechem_register(register: RegisterFn) -> None:
    register(
        kind="calibrator",
        name="split-quantile",
        factory="safechem_extras.calibrator:SplitQuantileCalibrator",
        config=SplitQuantileConfig,
        description="per-step split-conformal quantiles: the ceil((n + 1) q)-th smallest sample",
    )
    register(
        kind="switcher",
        name="hysteresis",
        factory="safechem_extras.switcher:HysteresisSwitcher",
        config=HysteresisConfig,
        description="a component flags after enter_steps crossings in a row, clears after "
        "exit_steps quiet steps in a row; switch when min_components are flagged",
    )
