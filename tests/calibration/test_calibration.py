"""The KDE calibrator against scipy.stats.gaussian_kde, plus its properties and errors."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq
from scipy.stats import gaussian_kde

import safechem_core
from safechem_core.calibration import KdeCalibrator, kde_cdf, kde_fit, kde_thresholds
from safechem_core.errors import CalibrationError, ConfigError
from safechem_core.schemas import CalibratorConfig, Thresholds

QS = (0.90, 0.95, 0.99)


def reference_thresholds(x: np.ndarray, qs: tuple[float, ...]) -> tuple[np.ndarray, float]:
    """theta from scipy: integrate_box_1d as the CDF, brentq as the root finder."""
    pos = x[x > 0]
    kde = gaussian_kde(pos)
    h = float(np.sqrt(kde.covariance[0, 0]))
    lo, hi = pos.min() - 10 * h, pos.max() + 10 * h
    scale = float(np.quantile(pos, 0.5))
    theta = [
        brentq(
            lambda v, q=q: kde.integrate_box_1d(-np.inf, v) - q,
            lo,
            hi,
            xtol=1e-14 * scale,
            rtol=1e-15,
        )
        for q in qs
    ]
    return np.array(theta), h


def ragged_samples(rng: np.random.Generator) -> list[np.ndarray]:
    """Five components of different lengths and shapes, some with zero padding."""
    return [
        rng.lognormal(-3.0, 1.0, 1500),
        rng.gamma(2.0, 0.01, 900),
        np.concatenate([rng.lognormal(-4, 0.3, 600), rng.lognormal(-1, 0.5, 150)]),
        (rng.pareto(1.5, 1200) + 1.0) * 1e-3,  # heavy tail
        np.concatenate([np.zeros(300), rng.standard_cauchy(700) ** 2 * 1e-4]),  # zeros + heavy
    ]


@pytest.fixture(scope="module")
def ragged() -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
    cols = ragged_samples(np.random.default_rng(7))
    refs = [reference_thresholds(c, QS) for c in cols]
    theta = np.stack([r[0] for r in refs], axis=1)
    h = np.array([r[1] for r in refs])
    return cols, theta, h


@pytest.mark.parametrize(("method", "rtol"), [("exact", 1e-6), ("binned", 1e-4)])
def test_matches_scipy_reference(ragged, method: str, rtol: float) -> None:
    cols, ref_theta, ref_h = ragged
    fit = kde_fit(cols, QS, method)
    assert fit.theta.shape == (3, 5)
    np.testing.assert_allclose(fit.theta, ref_theta, rtol=rtol, atol=0)
    np.testing.assert_allclose(fit.bandwidths, ref_h, rtol=1e-12)
    assert fit.n_samples.tolist() == [int(np.count_nonzero(c > 0)) for c in cols]
    assert fit.method == method


def test_cdf_matches_scipy_integrate_box(ragged) -> None:
    x = ragged[0][2]
    kde = gaussian_kde(x)
    h = float(np.sqrt(kde.covariance[0, 0]))
    v = np.quantile(x, [0.01, 0.5, 0.9, 0.999])
    ref = [kde.integrate_box_1d(-np.inf, vv) for vv in v]
    np.testing.assert_allclose(kde_cdf(x, h, v), ref, rtol=1e-12)


def test_cdf_at_theta_is_q(ragged) -> None:
    cols = ragged[0]
    fit = kde_fit(cols, QS)
    for i, c in enumerate(cols):
        F = kde_cdf(c[c > 0], fit.bandwidths[i], fit.theta[:, i])
        np.testing.assert_allclose(F, QS, rtol=0, atol=1e-12)


def test_binned_large_sample_matches_exact() -> None:
    rng = np.random.default_rng(3)
    cols = [
        rng.lognormal(-3, 1, 60_000),
        (rng.pareto(1.2, 60_000) + 1) * 1e-3,
        rng.standard_cauchy(60_000) ** 2 * 1e-4,  # the upper grid cut must hold the roots
        np.round(rng.lognormal(-3, 0.5, 60_000), 3) + 1e-3,  # quantised: bins see repeated t
    ]
    exact = kde_thresholds(cols, QS, "exact")
    binned = kde_thresholds(cols, QS, "binned")
    np.testing.assert_allclose(binned, exact, rtol=1e-4)


def test_array_and_ragged_list_agree() -> None:
    x = np.random.default_rng(0).gamma(2.0, 1.0, size=(400, 3))
    np.testing.assert_array_equal(kde_thresholds(x), kde_thresholds([x[:, i] for i in range(3)]))


def test_zeros_are_dropped() -> None:
    x = np.random.default_rng(1).exponential(size=300)
    padded = np.concatenate([np.zeros(500), x, np.zeros(20)])
    a, b = kde_fit([x]), kde_fit([padded])
    np.testing.assert_array_equal(a.theta, b.theta)
    assert b.n_samples.tolist() == [300]


def test_quantile_order_is_kept() -> None:
    x = [np.random.default_rng(2).exponential(size=300)]
    fwd = kde_thresholds(x, (0.9, 0.95, 0.99))
    rev = kde_thresholds(x, (0.99, 0.9, 0.95))
    np.testing.assert_array_equal(rev[[1, 2, 0]], fwd)


# ---------------------------------------------------------------------- properties

positive_arrays = st.lists(
    st.floats(1e-6, 1e3, allow_nan=False, allow_infinity=False), min_size=2, max_size=60
).filter(lambda v: len(set(v)) > 1)
quantile_lists = st.lists(st.floats(0.01, 0.999), min_size=1, max_size=5, unique=True)


@settings(max_examples=40, deadline=None)
@given(positive_arrays, quantile_lists, st.sampled_from(["exact", "binned"]))
def test_theta_monotone_in_q(values: list[float], qs: list[float], method: str) -> None:
    qs = sorted(qs)
    theta = kde_thresholds([np.array(values)], qs, method)[:, 0]
    assert np.all(np.diff(theta) >= 0)


@settings(max_examples=30, deadline=None)
@given(positive_arrays, st.randoms(use_true_random=False))
def test_invariant_to_sample_order(values: list[float], rnd) -> None:
    shuffled = list(values)
    rnd.shuffle(shuffled)
    a = kde_thresholds([np.array(values)], QS)
    b = kde_thresholds([np.array(shuffled)], QS)
    np.testing.assert_allclose(a, b, rtol=1e-10)


@settings(max_examples=30, deadline=None)
@given(positive_arrays, st.floats(1e-4, 1e4), st.sampled_from(["exact", "binned"]))
def test_scale_equivariant(values: list[float], c: float, method: str) -> None:
    x = np.array(values)
    a = kde_thresholds([x], QS, method)
    b = kde_thresholds([c * x], QS, method)
    np.testing.assert_allclose(b, c * a, rtol=1e-9 if method == "exact" else 1e-6)


# ---------------------------------------------------------------------- errors


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        (np.array([0.1, -0.2, 0.3]), r"component 1: 1 of 3 samples are negative"),
        (np.array([0.1, np.nan, 0.3, np.inf]), r"component 1: 2 of 4 samples are NaN or inf"),
        (np.array([0.0, 0.0, 0.5]), r"component 1: only 1 positive sample\(s\) of 3"),
        (np.zeros(0), r"component 1: no samples"),
        (np.array([0.0, 0.2, 0.2, 0.2]), r"component 1: all 3 positive samples equal 0.2"),
    ],
)
def test_bad_component_is_named(bad: np.ndarray, match: str) -> None:
    good = np.random.default_rng(0).exponential(size=50)
    with pytest.raises(CalibrationError, match=match):
        kde_thresholds([good, bad])


@pytest.mark.parametrize("qs", [(0.0,), (1.0,), (0.5, 1.2), (float("nan"),), ()])
def test_bad_quantiles(qs) -> None:
    with pytest.raises(CalibrationError, match="quantile"):
        kde_thresholds([np.arange(1.0, 10.0)], qs)


def test_bad_shapes_and_method() -> None:
    with pytest.raises(CalibrationError, match=r"shape \(2, 3, 4\)"):
        kde_thresholds(np.ones((2, 3, 4)))
    with pytest.raises(CalibrationError, match=r"samples\[0\] has shape"):
        kde_thresholds([np.ones((3, 2))])
    with pytest.raises(CalibrationError, match="method 'fast' is unknown"):
        kde_thresholds([np.arange(1.0, 5.0)], method="fast")


# ---------------------------------------------------------------------- the registered calibrator


def test_registered_calibrator_returns_thresholds(ragged) -> None:
    cols, ref_theta, ref_h = ragged
    cal = safechem_core.create("calibrator", "kde", method="binned", n_bins=8192)
    assert isinstance(cal, KdeCalibrator)
    rec = cal.calibrate(cols, QS, estimator_key="abc123", components=[0, 1, 2, 3, 5])
    assert isinstance(rec, Thresholds)
    assert rec.components == [0, 1, 2, 3, 5]
    assert rec.method == "binned" and rec.estimator_key == "abc123"
    np.testing.assert_allclose(rec.theta, ref_theta, rtol=1e-4)
    np.testing.assert_allclose(rec.bandwidths, ref_h, rtol=1e-12)
    assert rec.n_samples == [int(np.count_nonzero(c > 0)) for c in cols]
    np.testing.assert_allclose(rec.theta_for(0.95), ref_theta[1], rtol=1e-4)


def test_the_calibrator_takes_its_config_model() -> None:
    cfg = CalibratorConfig(method="binned", n_bins=8192)
    assert KdeCalibrator(cfg).config is cfg and KdeCalibrator.from_config(cfg).config is cfg
    assert KdeCalibrator().config == CalibratorConfig()
    with pytest.raises(ConfigError, match=r"config is 'binned' \(str\), not a CalibratorConfig"):
        KdeCalibrator("binned")  # type: ignore[arg-type]  # the old keyword settings


def test_calibrator_errors_name_the_action_component() -> None:
    cal = KdeCalibrator()
    with pytest.raises(CalibrationError, match="component 6: only 0 positive"):
        cal.calibrate([np.arange(1.0, 5.0), np.zeros(4)], components=[2, 6])
    with pytest.raises(CalibrationError, match="strictly increasing"):
        cal.calibrate([np.arange(1.0, 5.0)], quantiles=(0.95, 0.9))
    with pytest.raises(CalibrationError, match="names 1 components but samples has 2"):
        cal.calibrate(np.ones((5, 2)), components=[0])
    with pytest.raises(CalibrationError, match=r"theta at q=0.01 is .* < 0"):
        cal.calibrate([np.array([1e-3, 1.0, 2.0])], quantiles=(0.01, 0.5))
    with pytest.raises(ConfigError, match="method"):
        safechem_core.create("calibrator", "kde", method="fast")


def test_a_theta_above_the_cap_is_a_calibration_error_naming_the_component() -> None:
    # found by the reliability property test: samples [1, 442] gave theta 1000.18 at q = 0.99,
    # which the Thresholds record refuses; the calibrator must say so in its own error type
    import safechem_core
    from safechem_core.errors import CalibrationError

    with pytest.raises(CalibrationError, match=r"component 0: theta at q=0\.99 is .* above 1000"):
        safechem_core.create("calibrator", "kde").calibrate([np.array([1.0, 442.0])])
