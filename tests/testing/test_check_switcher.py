"""`check_switcher` passes the real switcher and catches doubles that break one rule each."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

import safechem_core
from safechem_core.errors import ConformanceError
from safechem_core.interfaces import SwitchDecision
from safechem_core.layout import OBS_DIM
from safechem_core.switching import PeakWindowSwitcher, ProgressSwitcher
from safechem_core.testing import check_switcher


@pytest.mark.parametrize(
    "config",
    [
        {},
        {"latch": False},
        {"window": 0, "n_peaks": 1, "min_components": 1},
        {"window": 9, "n_peaks": 10, "min_components": 4},
        {"burn_in": 5},
        {"window": 0, "n_peaks": 1, "min_components": 2, "latch": False, "burn_in": 1},
    ],
)
def test_registered_switcher_passes(config: dict[str, Any]) -> None:
    check_switcher(lambda: safechem_core.create("switcher", "peak-window", **config))


PW_FAST = {"name": "peak-window", "config": {"window": 2, "n_peaks": 2, "min_components": 2}}
PROGRESS_FAST = {"name": "progress", "config": {"stall_s": 0.2, "latch": False}}


@pytest.mark.parametrize(
    ("name", "config"),
    [
        ("progress", {}),
        ("progress", {"stall_s": 0.1, "latch": False}),
        ("progress", {"stall_s": 1.0, "min_progress_m": 0.001}),
        ("any-of", {}),
        ("all-of", {"latch": False}),
        ("any-of", {"switchers": [PW_FAST, PROGRESS_FAST], "latch": False}),
        ("all-of", {"switchers": [PW_FAST, PROGRESS_FAST]}),
        ("any-of", {"switchers": [PW_FAST]}),
        ("all-of", {"switchers": [{"name": "any-of", "config": {}}, PW_FAST]}),
    ],
)
def test_progress_and_combined_switchers_pass(name: str, config: dict[str, Any]) -> None:
    check_switcher(lambda: safechem_core.create("switcher", name, **config))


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
            return SwitchDecision(d.flagged, d.counts + 1, d.switch, d.score)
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


class BurnInIgnored(PeakWindowSwitcher):
    @property
    def burn_in(self) -> int:  # claims 3, applies none
        return 3


class ScoreHalved(Alter):
    def alter(self, d, sigma2):
        assert d.score is not None
        return SwitchDecision(d.flagged, d.counts, d.switch, d.score * 0.5)


class ScoreOnlySometimes(Alter):
    def alter(self, d, sigma2):
        return d if int(self.steps[0]) % 2 else SwitchDecision(d.flagged, d.counts, d.switch)


class ObsOptional(ProgressSwitcher):
    def update(self, sigma2, theta, obs=None):
        if obs is None:
            obs = np.zeros((np.shape(sigma2)[0], OBS_DIM))
        return super().update(sigma2, theta, obs=obs)


class IgnoresStall(ProgressSwitcher):
    def update(self, sigma2, theta, obs=None):
        d = super().update(sigma2, theta, obs=obs)
        return SwitchDecision(d.flagged, d.counts, np.zeros_like(d.switch))


class NeedsObsNotBool(PeakWindowSwitcher):
    needs_obs = 1  # type: ignore[assignment]


class KeepsLatchAfterMaskReset(PeakWindowSwitcher):
    """Forgets the window of a reset env but not that it switched (the next episode would
    start on the backup)."""

    def reset(self, n_envs=None, mask=None):  # type: ignore[no-untyped-def]
        keep = self._switched.copy() if mask is not None else None
        super().reset(n_envs=n_envs, mask=mask)
        if keep is not None:
            self._switched |= keep


@pytest.mark.parametrize(
    ("double", "match"),
    [
        (NotASwitcher, "NotASwitcher: is not a Switcher"),
        (KeepsLatchAfterMaskReset, r"reset\(mask=\[True, False, ...\]\) .* still switched"),
        (NoResetNeeded, r"update\(\) before any reset\(\) was accepted"),
        (IntFlags, "flagged has dtype int8, expected kind 'b'"),
        (AlwaysSwitch, "variances far below theta gave flags/counts/switch at step 0"),
        (NeverSwitch, "variance 10x theta in every component .*did not switch"),
        (OffByOneWindow, r"one crossing at step 0 gave counts .* \(window=9, burn_in=0\)"),
        (
            BurnInIgnored,
            r"one crossing at step 3 \(after 3 in the burn-in\) gave counts .* burn_in=3\)",
        ),
        (ScoreHalved, "normalise the score so that the switch fires"),
        (ScoreOnlySometimes, "score is None at some steps only"),
        (ObsOptional, "needs_obs is True but obs=None was accepted"),
        (IgnoresStall, "no task progress\\) did not switch"),
        (NeedsObsNotBool, "needs_obs is 1, not a bool"),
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
