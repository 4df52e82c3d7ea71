"""Gaussian-KDE quantile thresholds of ensemble variances (paper Eqs. 3-6, spec/CALIBRATION.md).

Per component i the non-zero variances V_i of successful rollouts are smoothed with a Gaussian
kernel of Scott's bandwidth h = n**(-1/5) * std(V_i, ddof=1) (scipy's `gaussian_kde` convention),
and theta[i, q] = inf{v : F(v) >= q} where F(v) = mean_j Phi((v - x_j) / h) is the KDE's CDF.
F is continuous and strictly increasing, so theta solves F(theta) = q.

Two methods:

* ``"exact"``: a safeguarded Newton iteration (bisection inside a bracket that always holds the
  root) on the exact CDF, evaluated in vectorised chunks over the samples near the root.
* ``"binned"``: linear binning onto a uniform grid (spacing <= h / 16), the CDF and density on the
  grid by FFT convolution with the Gaussian CDF / PDF kernels, then a quadratic step inside the
  grid cell. For millions of samples; its error is measured against ``"exact"`` in
  bench/bench_kde.py.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import scipy.fft as sfft
from scipy.special import ndtr

from ..errors import CalibrationError

Method = Literal["exact", "binned"]
METHODS: tuple[str, ...] = ("exact", "binned")
DEFAULT_QUANTILES: tuple[float, float, float] = (0.90, 0.95, 0.99)

#: quantiles are restricted to [Q_MIN, 1 - Q_MIN] so that the bracket below always holds the root
Q_MIN = 1e-12
#: F(min - 8h) <= Phi(-8) ~ 6e-16 < Q_MIN and F(max + 8h) >= 1 - 6e-16 > 1 - Q_MIN
_BRACKET_H = 8.0
#: kernel truncation: Phi(-12) ~ 2e-33, far below float64 resolution of F
_TAIL_H = 12.0
#: binned grid spacing is at most h / _BINS_PER_H
_BINS_PER_H = 16.0
_MAX_BINS = 1 << 22
_CHUNK = 1 << 18  # samples per chunk of the exact CDF (x Q values at once)
_INV_SQRT_2PI = 1.0 / np.sqrt(2.0 * np.pi)


@dataclass(frozen=True)
class KdeFit:
    """The result of `kde_fit`.

    Attributes:
        theta: `(Q, A)` thresholds, one row per quantile (variance units).
        quantiles: the Q quantiles, in the order given.
        bandwidths: `(A,)` Scott's bandwidth h per component (variance units).
        n_samples: `(A,)` positive samples used per component (zeros are dropped).
        method: ``"exact"`` or ``"binned"``.
    """

    theta: np.ndarray
    quantiles: tuple[float, ...]
    bandwidths: np.ndarray
    n_samples: np.ndarray
    method: str


def as_components(samples: Any) -> list[np.ndarray]:
    """Split `samples` into one float64 1-D array per component.

    Args:
        samples: an `(N, A)` array (columns are components) or a sequence of A 1-D arrays of
            possibly different lengths (ragged).

    Raises:
        CalibrationError: for any other shape.
    """
    if isinstance(samples, np.ndarray) or not isinstance(samples, Sequence):
        arr = np.asarray(samples, dtype=np.float64)
        if arr.ndim != 2:
            raise CalibrationError(
                f"samples must be an (N, A) array or a list of A 1-D arrays; got an array of "
                f"shape {arr.shape}. Fix: for padded rollouts (E, H, A) pass "
                "sigma2.reshape(-1, A)."
            )
        return [np.ascontiguousarray(arr[:, i]) for i in range(arr.shape[1])]
    out = []
    for i, col in enumerate(samples):
        a = np.asarray(col, dtype=np.float64)
        if a.ndim != 1:
            raise CalibrationError(
                f"samples[{i}] has shape {a.shape}; each component must be a 1-D array. "
                "Fix: pass a list of 1-D arrays, or one (N, A) array."
            )
        out.append(a)
    if not out:
        raise CalibrationError("samples has no components (A = 0). Fix: pass at least one.")
    return out


def validate_quantiles(quantiles: Sequence[float]) -> tuple[float, ...]:
    """Check each q is finite and inside [1e-12, 1 - 1e-12]; returns them as a tuple."""
    qs = tuple(float(q) for q in np.atleast_1d(np.asarray(quantiles, dtype=np.float64)))
    if not qs:
        raise CalibrationError("quantiles is empty. Fix: pass e.g. (0.90, 0.95, 0.99).")
    for q in qs:
        if not (Q_MIN <= q <= 1.0 - Q_MIN):
            raise CalibrationError(
                f"quantile {q} is outside (0, 1) (allowed: [{Q_MIN}, 1 - {Q_MIN}]). "
                "Fix: pass quantiles such as 0.90, 0.95, 0.99."
            )
    return qs


def positive_samples(x: np.ndarray, label: str) -> np.ndarray:
    """The positive entries of one component's samples, after validating them.

    Zeros are dropped (the paper's zero padding). Raises `CalibrationError` naming the component
    and the count for negative or non-finite samples, fewer than 2 positive samples, or positive
    samples that are all equal (zero variance: the bandwidth would be 0, the KDE undefined).
    """
    if x.size == 0:
        raise CalibrationError(
            f"{label}: no samples (0 values). Fix: calibrate on successful rollouts that have "
            "non-zero variance in this component."
        )
    lo, hi = float(x.min()), float(x.max())
    if not (np.isfinite(lo) and np.isfinite(hi)):
        bad = int(np.count_nonzero(~np.isfinite(x)))
        raise CalibrationError(
            f"{label}: {bad} of {x.size} samples are NaN or infinite. Fix: drop those steps "
            "(a non-finite variance means the estimator failed) before calibrating."
        )
    if lo < 0.0:
        neg = int(np.count_nonzero(x < 0.0))
        raise CalibrationError(
            f"{label}: {neg} of {x.size} samples are negative (min {lo:.6g}); variances are "
            ">= 0. Fix: pass the ensemble variance sigma2, not actions or differences."
        )
    pos = x if lo > 0.0 else x[x > 0.0]
    if pos.size < 2:
        raise CalibrationError(
            f"{label}: only {pos.size} positive sample(s) of {x.size} (zeros are padding and "
            "dropped); a KDE needs at least 2. Fix: calibrate on more successful rollouts."
        )
    if float(pos.min()) == hi:
        raise CalibrationError(
            f"{label}: all {pos.size} positive samples equal {hi:.6g}; their standard deviation "
            "is 0, so Scott's bandwidth is 0 and the KDE is undefined. Fix: check the "
            "estimator (identical members?) or calibrate on more varied rollouts."
        )
    return pos


def scott_bandwidth(x: np.ndarray) -> float:
    """h = n**(-1/5) * std(x, ddof=1): scipy `gaussian_kde`'s default for 1-D data."""
    return float(x.size ** (-0.2) * np.std(x, ddof=1))


def kde_cdf(x: np.ndarray, h: float, v: np.ndarray) -> np.ndarray:
    """F(v) = mean_j Phi((v - x_j) / h), evaluated exactly in chunks.

    Args:
        x: `(n,)` samples. h: bandwidth. v: `(m,)` evaluation points.

    Returns:
        `(m,)` CDF values.
    """
    cdf, _ = _cdf_pdf(np.asarray(x, np.float64), h, np.atleast_1d(np.asarray(v, np.float64)))
    return cdf


def _cdf_pdf(x: np.ndarray, h: float, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sums over `x` of Phi((v - x) / h) and phi((v - x) / h) / h, divided by len(x)."""
    n = x.size
    cdf = np.zeros(v.size)
    pdf = np.zeros(v.size)
    inv_h = 1.0 / h
    step = max(1, _CHUNK // max(1, v.size))
    vs = v[:, None] * inv_h
    for start in range(0, n, step):
        z = vs - x[None, start : start + step] * inv_h
        cdf += ndtr(z).sum(axis=1)
        np.square(z, out=z)
        z *= -0.5
        pdf += np.exp(z, out=z).sum(axis=1)
    return cdf / n, pdf * (_INV_SQRT_2PI * inv_h / n)


class _LocalCdf:
    """The exact CDF near a set of points, from the samples within 40 h of them.

    Samples further than 12 h below an evaluation point contribute Phi(>12) = 1 (to 2e-33),
    those further above contribute 0, so only the samples near the roots are evaluated. Points
    outside the prepared range fall back to the full sum.
    """

    def __init__(self, x: np.ndarray, h: float, centre_lo: float, centre_hi: float) -> None:
        self.x, self.h, self.n = x, h, x.size
        lo, hi = centre_lo - 40.0 * h, centre_hi + 40.0 * h
        self.valid = (lo + _TAIL_H * h, hi - _TAIL_H * h)
        inside = (x >= lo) & (x <= hi)
        self.local = x[inside]
        self.n_below = int(np.count_nonzero(x < lo))

    def __call__(self, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ok = (v >= self.valid[0]) & (v <= self.valid[1])
        cdf = np.empty(v.size)
        pdf = np.empty(v.size)
        if ok.any():
            c, p = _cdf_pdf(self.local, self.h, v[ok])
            frac = self.local.size / self.n
            cdf[ok] = self.n_below / self.n + c * frac
            pdf[ok] = p * frac
        if not ok.all():
            cdf[~ok], pdf[~ok] = _cdf_pdf(self.x, self.h, v[~ok])
        return cdf, pdf


def _exact_quantiles(x: np.ndarray, h: float, qs: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Solve F(theta) = q for every q: safeguarded Newton from `start`, bisection fallback.

    The bracket [min - 8h, max + 8h] holds every root (F there is below 1e-15 / above
    1 - 1e-15); each evaluation shrinks it, and a Newton step that leaves it or does not halve
    the previous step is replaced by bisection, so the iteration always converges.
    """
    lo = np.full(qs.size, float(x.min()) - _BRACKET_H * h)
    hi = np.full(qs.size, float(x.max()) + _BRACKET_H * h)
    v = np.clip(start, lo, hi)
    cdf = _LocalCdf(x, h, float(v.min()), float(v.max()))
    prev_step = hi - lo
    active = np.arange(qs.size)
    for _ in range(200):
        F, f = cdf(v[active])
        q = qs[active]
        below = q > F
        lo[active] = np.where(below, v[active], lo[active])
        hi[active] = np.where(below, hi[active], v[active])
        with np.errstate(divide="ignore", invalid="ignore"):
            newton = v[active] - (F - q) / f
        l_a, h_a = lo[active], hi[active]
        bad = ~np.isfinite(newton) | (newton < l_a) | (newton > h_a)
        bad |= np.abs(newton - v[active]) > 0.5 * prev_step[active]
        nxt = np.where(bad, 0.5 * (l_a + h_a), newton)
        nxt = np.where(F == q, v[active], nxt)  # an exact root stays put
        step = np.abs(nxt - v[active])
        prev_step[active] = step
        v[active] = nxt
        tol = 1e-13 * np.maximum(np.abs(nxt), h)
        done = (step <= tol) | (h_a - l_a <= tol) | (F == q)
        active = active[~done]
        if active.size == 0:
            break
    return v


def _upper_cut(mean: float, std: float, h: float, q_max: float) -> float:
    """A point above every theta_q, q <= q_max, from Cantelli's inequality (heavy tails).

    F(v) >= F_emp(v - 6h) Phi(6), and for w > mean, F_emp(w) >= 1 - s^2 / (s^2 + (w - mean)^2)
    (s: the sample std, ddof=1, which only loosens the bound). So F(u) >= q_max at
    u = mean + s sqrt(p / (1 - p)) + 6h with p = q_max / Phi(6). Returns inf if p >= 1.
    """
    p = q_max / float(ndtr(6.0))
    if p >= 1.0:
        return float("inf")
    return float(mean + std * np.sqrt(p / (1.0 - p)) + 6.0 * h)


def _binned_grid(
    x: np.ndarray, h: float, n_bins: int, q_max: float, mean: float, std: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Grid `g` over [min - 8h, b] and the KDE's CDF and density at its nodes.

    b = max + 8h, or, for heavy tails, `_upper_cut` + 12h: samples above b contribute less than
    Phi(-12) ~ 2e-33 to F(v) at any v <= b - 12h, the range that holds every theta (they still
    count in n).

    Linear binning puts each sample's unit weight on its two neighbouring nodes (preserving mass
    and mean); the CDF is then sum_m w_m Phi((g_k - g_m) / h) / n, computed as an exact
    cumulative sum of the weights plus an FFT convolution with the residual Phi(d) - step(d),
    which vanishes beyond 12 h. Linear interpolation of a kernel K between the nodes around a
    sample at fraction t of its cell overestimates K(x) by t (1 - t) delta^2 K''(x) / 2; that
    term is binned too (weights t (1 - t) at the cell's midpoint) and subtracted, so the error
    is third order in delta / h whatever the samples' positions within the cells.
    """
    n = x.size
    a = float(x.min()) - _BRACKET_H * h
    b = float(x.max()) + _BRACKET_H * h
    cut = _upper_cut(mean, std, h, q_max) + _TAIL_H * h
    if cut < b - _TAIL_H * h:
        b = cut
        x = x[x < b - h]  # the dropped samples lie > 11 h above every candidate root
    n_grid = int(min(_MAX_BINS, max(n_bins, np.ceil((b - a) / h * _BINS_PER_H) + 1)))
    delta = (b - a) / (n_grid - 1)
    t = x - a
    t *= 1.0 / delta
    idx = t.astype(np.intp)  # in [0, n_grid - 2]: every kept sample is > h inside [a, b]
    t -= idx
    frac_sum = np.bincount(idx, weights=t, minlength=n_grid)
    w = np.bincount(idx, minlength=n_grid) - frac_sum
    w[1:] += frac_sum[:-1]
    t *= t  # sum t (1 - t) = sum t - sum t^2: the second-order term, at the cell midpoints
    w2 = frac_sum - np.bincount(idx, weights=t, minlength=n_grid)
    half = int(min(np.ceil(_TAIL_H * h / delta), n_grid))
    d = np.arange(-half, half + 1) * (delta / h)
    step = (d > 0).astype(np.float64)
    step[half] = 0.5
    z = d - 0.5 * delta / h  # node k minus the midpoint of the cell right of node m
    phi_z = np.exp(-0.5 * z * z) * _INV_SQRT_2PI
    c2 = 0.5 * (delta / h) ** 2
    kern_cdf = ndtr(d) - step
    kern_cdf2 = c2 * (-z * phi_z)  # delta^2 / 2 * d^2/dx^2 Phi((v - x) / h)
    kern_pdf = np.exp(-0.5 * d * d) * (_INV_SQRT_2PI / h)
    kern_pdf2 = c2 * (z * z - 1.0) * phi_z / h
    size = sfft.next_fast_len(n_grid + 2 * half, real=True)
    fw, fw2 = sfft.rfft(w, size), sfft.rfft(w2, size)

    def conv(k1: np.ndarray, k2: np.ndarray) -> np.ndarray:
        spec = fw * sfft.rfft(k1, size) - fw2 * sfft.rfft(k2, size)
        return np.asarray(sfft.irfft(spec, size)[half : half + n_grid])

    cum = np.cumsum(w) - 0.5 * w
    F = np.maximum.accumulate(np.clip((cum + conv(kern_cdf, kern_cdf2)) / n, 0.0, 1.0))
    f = np.maximum(conv(kern_pdf, kern_pdf2) / n, 0.0)
    grid = a + delta * np.arange(n_grid)
    return grid, F, f


def _binned_quantiles(x: np.ndarray, qs: np.ndarray, n_bins: int) -> tuple[np.ndarray, float]:
    """Invert the gridded CDF: locate the cell, then solve the local quadratic model.

    Returns the thresholds `(Q,)` and Scott's bandwidth h.
    """
    mean = float(x.mean())
    dev = x - mean
    std = float(np.sqrt(np.dot(dev, dev) / (x.size - 1)))
    del dev
    h = x.size ** (-0.2) * std
    grid, F, f = _binned_grid(x, h, n_bins, float(qs.max()), mean, std)
    k = np.clip(np.searchsorted(F, qs, side="left") - 1, 0, grid.size - 2)
    delta = grid[1] - grid[0]
    # F(g_k + s) ~ F_k + f_k s + (f_{k+1} - f_k) s^2 / (2 delta), s in [0, delta]
    c = F[k] - qs
    b_ = f[k]
    a_ = 0.5 * (f[k + 1] - f[k]) / delta
    disc = np.maximum(b_ * b_ - 4.0 * a_ * c, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = -2.0 * c / (b_ + np.sqrt(disc))
        lin = (qs - F[k]) / (F[k + 1] - F[k]) * delta
    s = np.where(np.isfinite(s), s, np.where(np.isfinite(lin), lin, 0.0))
    return np.asarray(grid[k] + np.clip(s, 0.0, delta)), h


def kde_fit(
    samples: Any,
    quantiles: Sequence[float] = DEFAULT_QUANTILES,
    method: Method | str = "exact",
    *,
    n_bins: int = 4096,
    labels: Sequence[Any] | None = None,
) -> KdeFit:
    """KDE thresholds plus the bandwidths and sample counts behind them.

    Args:
        samples: `(N, A)` array or a list of A 1-D arrays (ragged), variances (>= 0).
        quantiles: Q values in (0, 1), any order; row r of `theta` belongs to `quantiles[r]`.
        method: ``"exact"`` or ``"binned"`` (see the module docstring).
        n_bins: minimum grid size for the binned method (the grid is refined to h / 16).
        labels: names of the components for error messages (default: their indices).

    Raises:
        CalibrationError: bad shapes, bad quantiles, or a component with negative / non-finite
            samples, fewer than 2 positive samples, or zero spread.
    """
    if method not in METHODS:
        raise CalibrationError(f"method {method!r} is unknown. Fix: use one of {list(METHODS)}.")
    qs = validate_quantiles(quantiles)
    comps = as_components(samples)
    names = list(labels) if labels is not None else list(range(len(comps)))
    if len(names) != len(comps):
        raise CalibrationError(f"{len(names)} labels for {len(comps)} components")
    q_arr = np.asarray(qs)
    theta = np.empty((len(qs), len(comps)))
    bandwidths = np.empty(len(comps))
    counts = np.empty(len(comps), dtype=np.int64)
    for i, col in enumerate(comps):
        x = positive_samples(col, f"component {names[i]}")
        # the KDE is scale-equivariant: fit in units of the largest sample, so that squares of
        # extreme magnitudes (variances span many decades) neither overflow nor underflow
        scale = float(x.max())
        xs = x / scale
        approx, h = _binned_quantiles(xs, q_arr, n_bins)
        t = approx if method == "binned" else _exact_quantiles(xs, h, q_arr, approx)
        theta[:, i] = t * scale
        bandwidths[i] = h * scale
        counts[i] = x.size
    # F is strictly increasing, so theta is too; keep float noise (1e-13) from breaking that
    order = np.argsort(q_arr, kind="stable")
    theta[order] = np.maximum.accumulate(theta[order], axis=0)
    return KdeFit(theta, qs, bandwidths, counts, str(method))


def kde_thresholds(
    samples: Any,
    quantiles: Sequence[float] = DEFAULT_QUANTILES,
    method: Method | str = "exact",
    *,
    n_bins: int = 4096,
) -> np.ndarray:
    """theta[r, i] = inf{v : F_i(v) >= quantiles[r]} of each component's KDE; `(Q, A)`.

    See `kde_fit` for the arguments and errors; this returns only its `theta`.
    """
    return kde_fit(samples, quantiles, method, n_bins=n_bins).theta
