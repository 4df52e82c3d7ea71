"""The plugin's own CI: the SDK's conformance kit on both components, and their registration."""

from __future__ import annotations

import numpy as np
import pytest
from safechem_extras.calibrator import SplitQuantileCalibrator
from safechem_extras.config import HysteresisConfig, SplitQuantileConfig
from safechem_extras.switcher import HysteresisSwitcher

import safechem_core
from safechem_core.errors import CalibrationError
from safechem_core.testing import check_calibrator, check_switcher


def test_the_calibrator_conforms() -> None:
    check_calibrator(SplitQuantileCalibrator)


@pytest.mark.parametrize("latch", [True, False])
def test_the_switcher_conforms(latch: bool) -> None:
    check_switcher(lambda: HysteresisSwitcher(HysteresisConfig(latch=latch)))
    check_switcher(lambda: HysteresisSwitcher(HysteresisConfig(enter_steps=1, exit_steps=9)))


def test_theta_is_the_conformal_rank() -> None:
    x = np.arange(1.0, 20.0)  # n = 19: ceil(20 * 0.9) = 18 -> the 18th smallest
    rec = SplitQuantileCalibrator(SplitQuantileConfig(margin=2.0)).calibrate([x], (0.9,))
    assert rec.theta == [[36.0]] and rec.n_samples == [19]
    with pytest.raises(CalibrationError, match="at least 99"):
        SplitQuantileCalibrator().calibrate([x], (0.99,))


def test_a_flag_clears_only_after_exit_steps_quiet_steps() -> None:
    sw = HysteresisSwitcher(HysteresisConfig(enter_steps=2, exit_steps=3, min_components=1))
    sw.reset(n_envs=1)
    theta = np.ones(1)
    seq = [2.0, 2.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0]  # over, over, quiet x2, over, quiet x3
    flags = [bool(sw.update(np.array([[v]]), theta).flagged[0, 0]) for v in seq]
    assert flags == [False, True, True, True, True, True, True, False]


def test_registered_by_the_entry_point() -> None:
    cal = safechem_core.create("calibrator", "split-quantile", margin=1.5)
    sw = safechem_core.create("switcher", "hysteresis", enter_steps=4)
    assert cal.config.margin == 1.5 and sw.config.enter_steps == 4
