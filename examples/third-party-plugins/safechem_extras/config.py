"""The config models: the one source of each component's settings (imported by the hook, so
they stay free of anything heavy)."""

from __future__ import annotations

from pydantic import Field

from safechem_core.schemas import StrictModel


class SplitQuantileConfig(StrictModel):
    """Settings of the ``split-quantile`` calibrator."""

    margin: float = Field(
        1.0, ge=1.0, le=100.0, description="theta is this times the conformal quantile (>= 1)"
    )


class HysteresisConfig(StrictModel):
    """Settings of the ``hysteresis`` switcher."""

    enter_steps: int = Field(
        3, ge=1, le=1000, description="crossings (sigma2 >= theta) in a row that flag a component"
    )
    exit_steps: int = Field(
        5, ge=1, le=1000, description="steps below theta in a row that clear a flagged component"
    )
    min_components: int = Field(3, ge=1, description="flagged components that switch")
    latch: bool = Field(True, description="stay switched until the env's reset")
