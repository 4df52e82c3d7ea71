"""The ``conformal`` calibrator: its score against a plain loop, and its false-alarm bound.

The bound is checked the way it is stated: calibrate on successful toy episodes, then run a
peak-window switcher of the stated kind over a FRESH successful episode (disjoint seeds), many
times over; the number of alarms is binomial with a rate at most alpha.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import binom

import safechem_core
from safechem_core.calibration import ConformalCalibrator
from safechem_core.errors import CalibrationError
from safechem_core.pipeline.toy import RiskyToyConfig, RiskyToyEstimator
from safechem_core.schemas import ConformalCalibratorConfig
from safechem_core.switching import detect
from safechem_core.testing.doubles import ToyTaskEnv

QS = (0.9, 0.95)


def toy_nominal_episodes(n_envs: int, seed0: int) -> list[np.ndarray]:
    """The successful episodes of `n_envs` toy rollouts (seeds seed0..), `(T_e, 7)` sigma2."""
    env = ToyTaskEnv(n_envs=n_envs)
    est = RiskyToyEstimator(RiskyToyConfig())
    obs, _ = env.reset(seed=np.arange(seed0, seed0 + n_envs))
    est.reset(n_envs=n_envs)
    sig, done = [], np.zeros(n_envs, dtype=bool)
    success, length = np.zeros(n_envs, dtype=bool), np.zeros(n_envs, dtype=int)
    for t in range(env.max_steps):
        out = est.predict(obs)
        sig.append(out.sigma2[:, :7])
        obs, _, term, trunc, info = env.step(out.action)
        new = (term | trunc) & ~done
        success[new], length[new] = info["success"][new], t + 1
        done |= new
        if done.all():
            break
    s = np.stack(sig, axis=1)
    return [s[e, : length[e]] for e in range(n_envs) if success[e]]


@pytest.fixture(scope="module")
def pool() -> list[np.ndarray]:
    eps = toy_nominal_episodes(3000, seed0=10_000)
    assert len(eps) > 1500  # about 70 % of the toy-risky episodes succeed
    return eps


def fires(ep: np.ndarray, theta: np.ndarray, window: int, k: int, burn_in: int) -> bool:
    """A peak-window switcher with n_peaks = 1 (the most sensitive) on one episode."""
    det = detect(ep, theta, window=window, n_peaks=1, min_components=k, burn_in=burn_in)
    return int(det.first_switch) >= 0


@pytest.mark.slow
@pytest.mark.parametrize(
    ("config", "n_cal", "n_trials"),
    [
        ({}, 80, 600),
        ({"min_components": 2, "burn_in": 5, "window": 8, "fit_fraction": 0.3}, 60, 300),
    ],
)
def test_false_alarms_on_fresh_episodes_within_the_bound(
    pool: list[np.ndarray], config: dict, n_cal: int, n_trials: int
) -> None:
    """Per trial: a fresh calibration set and ONE fresh episode, so alarms ~ Binomial(trials, p).

    p <= 1 - ceil((n + 1) q) / (n + 1) <= alpha by the conformal argument (the trials are
    independent draws from the pool, the test episode disjoint from its calibration set).
    Slack: the count may exceed trials * alpha only up to the binomial's 0.999 quantile (a
    correct implementation fails one run in 1000); and it must not fall below the 0.001
    quantile at alpha - 1 / (n + 1), the floor for continuous scores, so that a calibrator
    that is merely conservative (theta = inf) does not pass either.
    """
    cal = safechem_core.create("calibrator", "conformal", **config)
    cfg = cal.config
    alarms = np.zeros(len(QS), dtype=int)
    n_conf = None
    for trial in range(n_trials):
        order = np.random.default_rng(trial).permutation(len(pool))
        cal_eps = [pool[i] for i in order[:n_cal]]
        fresh = pool[order[n_cal]]
        rec = cal.calibrate(None, QS, components=list(range(7)), episodes=cal_eps)
        assert rec.false_alarm is not None
        n_conf = rec.false_alarm.n_conformal_episodes
        for r, q in enumerate(QS):
            alarms[r] += fires(
                fresh, rec.theta_for(q), int(cfg.window), cfg.min_components, cfg.burn_in
            )
    assert n_conf is not None
    for r, q in enumerate(QS):
        alpha = 1.0 - q
        exact = 1.0 - math.ceil((n_conf + 1) * q - 1e-9) / (n_conf + 1)
        assert exact <= alpha + 1e-12
        hi = binom.ppf(0.999, n_trials, exact)
        lo = binom.ppf(0.001, n_trials, max(alpha - 1.0 / (n_conf + 1), 0.0))
        print(f"q={q}: {alarms[r]} alarms in {n_trials} (bound {exact:.4f}, band {lo}..{hi})")
        assert lo <= alarms[r] <= hi, (q, alarms[r], n_trials, lo, hi)


def reference_score(
    ep: np.ndarray, scales: np.ndarray, k: int, window: int | None, b: int
) -> float:
    """r_e straight from the definition: max_t kth_i max_{j in [t - w, t], j >= b} x / s."""
    x = ep / scales
    horizon, a = x.shape
    best = 0.0
    for t in range(b, horizon):
        lo = b if window is None else max(b, t - window)
        m = [max(x[j, i] for j in range(lo, t + 1)) for i in range(a)]
        best = max(best, sorted(m, reverse=True)[k - 1])
    return best


@pytest.mark.parametrize(
    "config",
    [{}, {"window": 0}, {"window": None}, {"window": 3, "burn_in": 4, "min_components": 1}],
)
def test_score_equals_plain_loop(config: dict) -> None:
    rng = np.random.default_rng(1)
    cal = ConformalCalibrator(ConformalCalibratorConfig(**config))
    c = cal.config
    scales = rng.uniform(0.5, 2.0, 4)
    for _ in range(30):
        ep = rng.exponential(size=(int(rng.integers(1, 25)), 4))
        want = reference_score(ep, scales, c.min_components, c.window, c.burn_in)
        assert cal.score(ep, scales) == pytest.approx(want, rel=1e-15)


def test_theta_is_the_conformal_quantile_times_the_scales() -> None:
    rng = np.random.default_rng(2)
    eps = [rng.lognormal(-3, 0.5, (int(rng.integers(20, 60)), 5)) for _ in range(120)]
    qs = (0.8, 0.9, 0.95)
    cal = ConformalCalibrator()
    rec = cal.calibrate(None, qs, "h", components=[0, 1, 2, 3, 5], episodes=eps)
    fa = rec.false_alarm
    assert fa is not None and rec.calibrator == "conformal" and rec.bandwidths is None
    assert rec.components == [0, 1, 2, 3, 5] and rec.estimator_key == "h"
    assert (fa.n_fit_episodes, fa.n_conformal_episodes) == (60, 60)
    assert fa.alpha == pytest.approx([0.2, 0.1, 0.05])
    order = np.random.default_rng(0).permutation(120)
    fit = [eps[i] for i in order[:60]]
    scales = np.array([np.quantile(np.concatenate([e[:, i] for e in fit]), 0.99) for i in range(5)])
    np.testing.assert_allclose(fa.scales, scales, rtol=1e-15)
    scores = np.sort([cal.score(eps[i], scales) for i in order[60:]])
    for r, q in enumerate(qs):
        rank = math.ceil(61 * q - 1e-9)
        assert fa.tau[r] == scores[rank - 1]
        np.testing.assert_allclose(rec.theta[r], fa.tau[r] * scales, rtol=2e-12)
        assert np.all(np.asarray(rec.theta[r]) > fa.tau[r] * scales)  # rounded up
    assert "probability at most alpha = 1 - q" in fa.statement


def test_burn_in_drops_the_first_steps() -> None:
    rng = np.random.default_rng(3)
    eps = [rng.lognormal(-3, 0.5, (40, 3)) for _ in range(60)]
    spiked = [np.r_[np.full((5, 3), 100.0), e] for e in eps]
    cfg = ConformalCalibratorConfig(burn_in=5)
    a = ConformalCalibrator(cfg).calibrate(None, (0.9,), episodes=spiked)
    b = ConformalCalibrator().calibrate(None, (0.9,), episodes=eps)
    np.testing.assert_array_equal(a.theta, b.theta)
    c = ConformalCalibrator().calibrate(None, (0.9,), episodes=spiked)
    assert np.all(np.asarray(c.theta) > 10 * np.asarray(b.theta))


def test_too_few_episodes_says_how_many() -> None:
    eps = [np.full((10, 3), 0.1) + 0.01 * i for i in range(50)]
    with pytest.raises(CalibrationError, match=r"q=0.99: split conformal needs at least 99 "):
        ConformalCalibrator().calibrate(None, (0.9, 0.99), episodes=eps)
    with pytest.raises(CalibrationError, match="at least 198 successful episodes"):
        ConformalCalibrator().calibrate(None, (0.9, 0.99), episodes=eps)
    ConformalCalibrator().calibrate(None, (0.9, 0.95), episodes=eps)  # 25 scored suffice
    with pytest.raises(CalibrationError, match="1 successful episode"):
        ConformalCalibrator().calibrate(None, episodes=eps[:1])


def test_episode_errors_name_the_episode() -> None:
    good = [np.full((10, 3), 0.1) for _ in range(30)]
    cal = ConformalCalibrator()
    with pytest.raises(CalibrationError, match="needs the successful episodes one by one"):
        cal.calibrate([np.ones(5)] * 3)
    bad = [*good[:4], np.r_[good[4][:-1], [[0.1, np.nan, 0.1]]], *good[5:]]
    with pytest.raises(CalibrationError, match=r"episodes\[4\]: 1 of 30 sigma2 values are NaN"):
        cal.calibrate(None, episodes=bad)
    with pytest.raises(CalibrationError, match=r"episodes\[2\] has 2 components"):
        cal.calibrate(None, episodes=[*good[:2], np.ones((4, 2))])
    with pytest.raises(CalibrationError, match=r"components .* names 2 components"):
        cal.calibrate(None, components=[0, 1], episodes=good)
    with pytest.raises(CalibrationError, match="min_components=3 but only 2"):
        cal.calibrate(None, episodes=[np.ones((4, 2))] * 30)
    zeros = [np.c_[np.zeros((10, 1)), np.full((10, 2), 0.1)] for _ in range(30)]
    with pytest.raises(CalibrationError, match="component 0: no positive sigma2"):
        cal.calibrate(None, episodes=zeros)
