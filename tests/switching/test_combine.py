"""``any-of`` / ``all-of``: the combined vote equals the children's votes combined by hand."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import safechem_core
from safechem_core.errors import ConfigError
from safechem_core.schemas import CombinedSwitcherConfig
from safechem_core.switching import AllOfSwitcher, AnyOfSwitcher, PeakWindowSwitcher
from tests.switching.switching_helpers import obs_with_potential, random_potential

PW = {"name": "peak-window", "config": {"window": 3, "n_peaks": 2, "min_components": 2}}
PROGRESS = {"name": "progress", "config": {"stall_s": 0.1}}


def children_by_hand(
    sigma2: np.ndarray, obs: np.ndarray, theta: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each child alone over the same steps: their scores (2, T, n), flags and counts."""
    pw = safechem_core.create("switcher", PW["name"], **PW["config"])
    pr = safechem_core.create("switcher", PROGRESS["name"], **PROGRESS["config"])
    n = sigma2.shape[1]
    pw.reset(n)
    pr.reset(n)
    scores, flagged, counts = [], [], []
    for t in range(sigma2.shape[0]):
        a = pw.update(sigma2[t], theta)
        b = pr.update(sigma2[t], theta, obs=obs[t])
        scores.append([a.score, b.score])
        flagged.append(a.flagged | b.flagged)
        counts.append(np.maximum(a.counts, b.counts))
    s = np.transpose(np.array(scores), (1, 0, 2))
    return s, np.array(flagged), np.array(counts)


@pytest.mark.parametrize("mode", ["any-of", "all-of"])
@pytest.mark.parametrize("latch", [True, False])
def test_vote_is_the_childrens_votes_combined(mode: str, latch: bool) -> None:
    rng = np.random.default_rng(7 + latch)
    horizon, n = 80, 4
    theta = np.array([1.0, 2.0, 0.5])
    sigma2 = rng.choice([0.0, 3.0], size=(horizon, n, 3), p=[0.55, 0.45]) * theta
    obs = obs_with_potential(random_potential(rng, horizon, n))
    scores, flagged, counts = children_by_hand(sigma2, obs, theta)
    votes = scores >= 1.0
    now = votes.any(axis=0) if mode == "any-of" else votes.all(axis=0)
    want_score = scores.max(axis=0) if mode == "any-of" else scores.min(axis=0)
    sw = safechem_core.create("switcher", mode, switchers=[PW, PROGRESS], latch=latch)
    assert sw.needs_obs
    sw.reset(n)
    latched = np.zeros(n, dtype=bool)
    for t in range(horizon):
        d = sw.update(sigma2[t], theta, obs=obs[t])
        latched |= now[t]
        np.testing.assert_array_equal(d.switch, latched if latch else now[t])
        np.testing.assert_array_equal(d.score, want_score[t])
        np.testing.assert_array_equal(d.flagged, flagged[t])
        np.testing.assert_array_equal(d.counts, counts[t])
    assert now.any() and not now.all(), "the case should switch somewhere, not everywhere"
    first = np.where(now.any(axis=0), now.argmax(axis=0), -1)
    np.testing.assert_array_equal(sw.switch_step, first)


def test_children_are_un_latched_votes_not_latched_switches() -> None:
    """all-of needs the children to vote at the same step; a latched child does not count."""
    child = {"name": "peak-window", "config": {"window": 0, "n_peaks": 1, "min_components": 1}}
    other = {
        "name": "peak-window",
        "config": {"window": 0, "n_peaks": 1, "min_components": 2},
    }
    sw = safechem_core.create("switcher", "all-of", switchers=[child, other])
    sw.reset(1)
    theta = np.ones(2)
    # step 0: only component 0 high (child votes, other does not); step 1: both low
    d0 = sw.update(np.array([[2.0, 0.0]]), theta)
    d1 = sw.update(np.array([[0.0, 0.0]]), theta)
    assert not d0.switch[0] and not d1.switch[0]
    d2 = sw.update(np.array([[2.0, 2.0]]), theta)
    assert d2.switch[0] and d2.score is not None and d2.score[0] == 1.0
    assert not sw.needs_obs  # no child reads the observation
    assert type(sw).needs_obs  # a host reading the class passes obs, which is harmless
    d3 = sw.decide(np.array([[2.0, 2.0]]), theta, obs=np.zeros((1, 29)))
    d4 = sw.update(np.array([[2.0, 2.0]]), theta, obs=np.zeros((1, 29)))
    assert d3.switch[0] and d4.switch[0]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0.0, 1.0), min_size=1, max_size=6))
def test_false_alarm_bounds(rates: list[float]) -> None:
    assert AnyOfSwitcher.false_alarm_bound(rates) == min(1.0, sum(rates))
    assert AllOfSwitcher.false_alarm_bound(rates) == min(rates)
    assert AllOfSwitcher.false_alarm_bound(rates) <= AnyOfSwitcher.false_alarm_bound(rates)


def test_union_bound_holds_on_simulated_alarms() -> None:
    """Dependent children: any-of's empirical rate stays under the bound from their rates."""
    rng = np.random.default_rng(3)
    common = rng.random(20_000) < 0.05
    a = common | (rng.random(20_000) < 0.03)
    b = common | (rng.random(20_000) < 0.02)
    rates = [float(a.mean()), float(b.mean())]
    assert float((a | b).mean()) <= AnyOfSwitcher.false_alarm_bound(rates)
    assert float((a & b).mean()) <= AllOfSwitcher.false_alarm_bound(rates)
    with pytest.raises(ConfigError, match="rates must lie in"):
        AnyOfSwitcher.false_alarm_bound([0.5, 1.5])
    with pytest.raises(ConfigError, match="child_rates is empty"):
        AllOfSwitcher.false_alarm_bound([])


class NoScore(PeakWindowSwitcher):
    """A child without a score: its (latched) switch stands in as 1.0 / 0.0."""

    def update(self, sigma2: Any, theta: Any) -> Any:
        d = super().update(sigma2, theta)
        return type(d)(d.flagged, d.counts, d.switch)


def test_a_child_without_a_score_votes_with_its_switch() -> None:
    from safechem_core.plugins import get_host

    host = get_host()

    class Plugin:
        @staticmethod
        @safechem_core.hookspecs.hookimpl
        def safechem_register(register: Any) -> None:
            register(
                kind="switcher",
                name="no-score-test",
                factory=lambda cfg: NoScore(window=0, n_peaks=1, min_components=1),
            )

    host.register_plugin(Plugin, name="no-score-test")
    try:
        sw = safechem_core.create(
            "switcher", "any-of", switchers=[{"name": "no-score-test"}], latch=False
        )
        sw.reset(1)
        out = [sw.update(np.array([[v]]), np.ones(1)) for v in (0.0, 2.0, 0.0)]
        assert [float(d.score[0]) for d in out] == [0.0, 1.0, 1.0]  # the child latches
        assert [bool(d.switch[0]) for d in out] == [False, True, True]
    finally:
        host.unregister_plugin("no-score-test")


def test_config_errors_name_the_child() -> None:
    with pytest.raises(Exception, match="nope"):
        safechem_core.create("switcher", "any-of", switchers=[{"name": "nope"}])
    with pytest.raises(ConfigError, match="window"):
        safechem_core.create(
            "switcher", "all-of", switchers=[{"name": "peak-window", "config": {"window": -1}}]
        )
    with pytest.raises(ConfigError, match="switchers"):
        safechem_core.create("switcher", "any-of", switchers=[])
    default = CombinedSwitcherConfig()
    assert [r.name for r in default.switchers] == ["peak-window", "progress"]
