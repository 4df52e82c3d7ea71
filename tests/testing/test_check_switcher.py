"""`check_switcher` passes the real switcher and catches doubles that break one rule each."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

import safechem_core
from safechem_core.errors import ConformanceError
from safechem_core.interfaces import SwitchDecision
from safechem_core.switching import PeakWindowSwitcher
from safechem_core.testing import check_switcher


@pytest.mark.parametrize(
    "config",
    [
        {},
        {"latch": False},
        {"window": 0, "n_peaks": 1, "min_components": 1},
        {"window": 9, "n_peaks": 10, "min_components": 4},
    ],
)
def test_registered_switcher_passes(config: dict[str, Any]) -> None:
    check_switcher(lambda: safechem_core.create("switcher", "peak-window", **config))


class NotASwitcher:
    def reset(self, n_envs=None, mask=None):
        pass


class NoResetNeeded(PeakWindowSwitcher):
    def __init__(self) -> None:
        super().__init__()
        self.reset()


class Alter(PeakWindowSwitcher):
    """The real switcher with its decision post-processed by `alter`."""

    def alter(self, d: SwitchDecision, sigma2: np.ndarray) -> SwitchDecision:
        return d

    def update(self, sigma2, theta):
        return self.alter(super().update(sigma2, theta), np.asarray(sigma2))


class IntFlags(Alter):
    def alter(self, d, sigma2):
        return SwitchDecision(d.flagged.astype(np.int8), d.counts, d.switch)


class AlwaysSwitch(Alter):
    def alter(self, d, sigma2):
        return SwitchDecision(d.flagged, d.counts, np.ones_like(d.switch))


class NeverSwitch(Alter):
    def alter(self, d, sigma2):
        return SwitchDecision(d.flagged, d.counts, np.zeros_like(d.switch))


class OffByOneWindow(PeakWindowSwitcher):
    @property
    def window(self) -> int:  # claims 9, counts over 10 + 1 steps
        return self.config.window - 1


class NoLatch(Alter):
    def alter(self, d, sigma2):
        return SwitchDecision(
            d.flagged, d.counts, np.count_nonzero(d.flagged, axis=1) >= self.min_components
        )


class FlagsAtOnePeakLess(Alter):
    def alter(self, d, sigma2):
        return SwitchDecision(d.counts >= self.n_peaks - 1, d.counts, d.switch)


class Nondeterministic(Alter):
    calls = 0

    def alter(self, d, sigma2):
        Nondeterministic.calls += 1
        if Nondeterministic.calls % 97 == 0:
            return SwitchDecision(d.flagged, d.counts, ~d.switch)
        return d


class MaskResetsAll(PeakWindowSwitcher):
    def reset(self, n_envs=None, mask=None):
        super().reset(n_envs=n_envs if mask is None else self.n_envs)


class IgnoresNaN(PeakWindowSwitcher):
    def update(self, sigma2, theta):
        return super().update(np.nan_to_num(np.asarray(sigma2, float), nan=0.0), theta)


class BroadcastsTheta(PeakWindowSwitcher):
    def update(self, sigma2, theta):
        s = np.asarray(sigma2, float)
        th = np.asarray(theta, float)
        return super().update(s, np.resize(th, s.shape[-1]) if s.ndim == 2 else th)


class WrongSwitchStep(PeakWindowSwitcher):
    @property
    def switch_step(self) -> np.ndarray:
        s = super().switch_step
        return np.where(s >= 0, s + 1, s)


@pytest.mark.parametrize(
    ("double", "match"),
    [
        (NotASwitcher, "NotASwitcher: is not a Switcher"),
        (NoResetNeeded, r"update\(\) before any reset\(\) was accepted"),
        (IntFlags, "flagged has dtype int8, expected kind 'b'"),
        (AlwaysSwitch, "variances far below theta gave flags/counts/switch at step 0"),
        (NeverSwitch, "variance 10x theta in every component did not switch"),
        (OffByOneWindow, r"one crossing at step 0 gave counts .* \(window=9\)"),
        (NoLatch, "latch=True but the switch released"),
        (FlagsAtOnePeakLess, r"flagged != \(counts >= n_peaks=8\)"),
        (Nondeterministic, "on the same inputs .* decided differently"),
        (MaskResetsAll, r"batch with reset\(mask=...\) differs from the same env run alone"),
        (IgnoresNaN, "steps of NaN variance in every component did not switch"),
        (BroadcastsTheta, "theta with one value too many was accepted"),
        (WrongSwitchStep, "switch_step is .* but the first switch was at step 7"),
    ],
)
def test_each_broken_rule_is_reported(double: type, match: str) -> None:
    with pytest.raises(ConformanceError, match=match):
        check_switcher(double)
