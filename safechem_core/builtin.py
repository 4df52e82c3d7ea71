"""The core's own components, registered through the same hook as any third-party plugin."""

from __future__ import annotations

from .hookspecs import RegisterFn, hookimpl
from .schemas import CalibratorConfig, SwitcherConfig


@hookimpl
def safechem_register(register: RegisterFn) -> None:
    register(
        kind="calibrator",
        name="kde",
        factory="safechem_core.calibration:KdeCalibrator.from_config",
        config=CalibratorConfig,
        description="Gaussian KDE (Scott's bandwidth) quantile thresholds per component",
    )
    register(
        kind="switcher",
        name="peak-window",
        factory="safechem_core.switching:PeakWindowSwitcher.from_config",
        config=SwitcherConfig,
        description="sliding-window peak detector; switch when >= min_components are flagged",
    )
