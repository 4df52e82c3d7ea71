"""`check_switcher`: the contract every `Switcher` plugin must meet.

Checks that need a setting (the window length, n_peaks, latching) run only when the switcher
exposes it as an attribute (`window`, `n_peaks`, `min_components`, `latch`), as
`PeakWindowSwitcher` does.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ..errors import ConformanceError
from ..interfaces import SwitchDecision, Switcher
from ._checks import expect_array, fail

THETA_BASE: tuple[float, ...] = (0.5, 1.0, 2.0, 4.0, 0.25, 3.0, 1.5)


def _setting(sw: Any, name: str) -> Any:
    value = getattr(sw, name, None)
    return value if isinstance(value, bool | int | np.integer) else None


def _horizon(sw: Any) -> int:
    """Steps long enough for a sustained signal to trigger a switch."""
    window = _setting(sw, "window")
    return int(window) + 1 if window is not None else 100


def _update(sw: Any, sigma2: np.ndarray, theta: np.ndarray) -> SwitchDecision:
    d = sw.update(sigma2, theta)
    n, a = sigma2.shape
    if not isinstance(d, SwitchDecision):
        fail(
            sw,
            f"update() returned {type(d).__name__}",
            "return safechem_core.interfaces.SwitchDecision",
        )
    expect_array(sw, d.flagged, "flagged", (n, a), dtype_kind="b")
    expect_array(sw, d.counts, "counts", (n, a), dtype_kind="iu")
    expect_array(sw, d.switch, "switch", (n,), dtype_kind="b")
    if np.any(d.counts < 0):
        fail(sw, "counts has negative entries", "counts are numbers of threshold crossings")
    return d


def _run(sw: Any, seq: np.ndarray, theta: np.ndarray) -> list[SwitchDecision]:
    sw.reset(n_envs=seq.shape[1])
    return [_update(sw, s, theta) for s in seq]


def _random_sequence(n_steps: int, n_envs: int, theta: np.ndarray, seed: int) -> np.ndarray:
    """`(n_steps, n_envs, A)` variances, each step above theta with probability 0.6."""
    rng = np.random.default_rng(seed)
    high = rng.random((n_steps, n_envs, theta.size)) < 0.6
    return np.where(high, 3.0, 0.2) * theta


def _check_is_switcher(sw: Any) -> None:
    if not isinstance(sw, Switcher):
        fail(sw, "is not a Switcher", "subclass safechem_core.interfaces.Switcher")


def _check_update_before_reset(sw: Any, theta: np.ndarray) -> None:
    try:
        sw.update(np.zeros((1, theta.size)), theta)
    except Exception as exc:
        if not str(exc):
            fail(
                sw,
                "update() before reset() raised an error with no message",
                "say that reset(n_envs) must come first",
            )
    else:
        fail(
            sw,
            "update() before any reset() was accepted",
            "raise an error until reset(n_envs) has been called",
        )


def _check_quiet(sw: Any, theta: np.ndarray, n_envs: int) -> None:
    quiet = np.broadcast_to(0.1 * theta, (50, n_envs, theta.size))
    for t, d in enumerate(_run(sw, np.ascontiguousarray(quiet), theta)):
        if d.switch.any() or d.flagged.any() or d.counts.any():
            fail(
                sw,
                f"variances far below theta gave flags/counts/switch at step {t}",
                "count only sigma2 >= theta as a crossing",
            )


def _check_sustained_high(sw: Any, theta: np.ndarray, n_envs: int) -> None:
    n = _horizon(sw)
    high = np.ascontiguousarray(np.broadcast_to(10.0 * theta, (n, n_envs, theta.size)))
    out = _run(sw, high, theta)
    if not out[-1].switch.all():
        fail(
            sw,
            f"{n} steps of variance 10x theta in every component did not switch",
            "flag components whose window is full of crossings and switch when enough are",
        )
    if not out[-1].flagged.all():
        fail(
            sw,
            f"after {n} steps of variance 10x theta not every component is flagged",
            "flag a component when its crossings reach n_peaks",
        )
    steps = getattr(sw, "switch_step", None)
    if steps is not None:
        first = int(np.argmax([bool(d.switch[0]) for d in out]))
        got = np.asarray(steps)
        if got.shape != (n_envs,) or not np.all(got == first):
            fail(
                sw,
                f"switch_step is {got.tolist()}, but the first switch was at step {first}",
                "switch_step holds the 0-based step of each env's first switch (-1 if none)",
            )


def _check_window_length(sw: Any, theta: np.ndarray) -> None:
    window = _setting(sw, "window")
    if window is None:
        return
    a = theta.size
    seq = np.full((int(window) + 3, 1, a), 0.1) * theta
    seq[0] = 10.0 * theta
    counts = [int(d.counts[0, 0]) for d in _run(sw, seq, theta)]
    want = [1] * (int(window) + 1) + [0, 0]
    if counts != want:
        fail(
            sw,
            f"one crossing at step 0 gave counts {counts} (window={window})",
            f"the window [t - window, t] holds window + 1 = {window + 1} steps; expected {want}",
        )


def _check_latch(sw: Any, theta: np.ndarray) -> None:
    latch = _setting(sw, "latch")
    if latch is None:
        return
    n = _horizon(sw)
    a = theta.size
    seq = np.concatenate([np.full((n, 1, a), 10.0), np.full((2 * n + 2, 1, a), 0.1)]) * theta
    out = [bool(d.switch[0]) for d in _run(sw, seq, theta)]
    if not out[n - 1]:
        fail(sw, "a sustained high variance did not switch", "see the window / n_peaks logic")
    if latch and not all(out[n - 1 :]):
        fail(
            sw,
            "latch=True but the switch released once the variance dropped",
            "keep switch True for every later step until reset",
        )
    if not latch and out[-1]:
        fail(
            sw,
            "latch=False but the switch stayed on long after the variance dropped",
            "with latch=False, switch follows the current step's vote",
        )


def _check_flags_follow_settings(sw: Any, theta: np.ndarray, n_envs: int) -> None:
    seq = _random_sequence(60, n_envs, theta, seed=11)
    out = _run(sw, seq, theta)
    n_peaks, min_comp = _setting(sw, "n_peaks"), _setting(sw, "min_components")
    window, latch = _setting(sw, "window"), _setting(sw, "latch")
    latched = np.zeros(n_envs, dtype=bool)
    for t, d in enumerate(out):
        if window is not None and np.any(d.counts > window + 1):
            fail(
                sw,
                f"counts {d.counts.max()} exceed the window's {window + 1} steps",
                "count crossings in [t - window, t] only",
            )
        if n_peaks is not None and not np.array_equal(d.flagged, d.counts >= n_peaks):
            fail(
                sw,
                f"at step {t} flagged != (counts >= n_peaks={n_peaks})",
                "flag a component exactly when its count reaches n_peaks",
            )
        if min_comp is not None:
            now = np.count_nonzero(d.flagged, axis=1) >= min_comp
            latched |= now
            want = latched if latch else now
            if latch is not None and not np.array_equal(d.switch, want):
                fail(
                    sw,
                    f"at step {t} switch={d.switch.tolist()} but {want.tolist()} follows "
                    f"from flagged, min_components={min_comp}, latch={latch}",
                    "switch when at least min_components are flagged (and latch if set)",
                )


def _check_determinism(sw: Any, make: Callable[[], Any], theta: np.ndarray, n_envs: int) -> None:
    seq = _random_sequence(40, n_envs, theta, seed=3)
    runs = [_run(sw, seq, theta), _run(sw, seq, theta), _run(make(), seq, theta)]
    for other, who in ((runs[1], "after reset() the same instance"), (runs[2], "a fresh one")):
        for t, (a, b) in enumerate(zip(runs[0], other)):
            same = (
                np.array_equal(a.flagged, b.flagged)
                and np.array_equal(a.counts, b.counts)
                and np.array_equal(a.switch, b.switch)
            )
            if not same:
                fail(
                    sw,
                    f"on the same inputs {who} decided differently at step {t}",
                    "reset() must clear all history; decisions must be deterministic",
                )


def _check_per_env_reset(sw: Any, make: Callable[[], Any], theta: np.ndarray) -> None:
    n_envs, n_steps = 3, 40
    seq = _random_sequence(n_steps, n_envs, theta, seed=7)
    rng = np.random.default_rng(8)
    resets = rng.random((n_steps, n_envs)) < 0.08
    resets[0] = False
    sw.reset(n_envs=n_envs)
    batch = []
    for t in range(n_steps):
        if resets[t].any():
            sw.reset(mask=resets[t].copy())
        batch.append(_update(sw, seq[t], theta))
    for e in range(n_envs):
        alone = make()
        alone.reset(n_envs=1)
        for t in range(n_steps):
            if resets[t, e]:
                alone.reset(n_envs=1)
            d = _update(alone, seq[t, e : e + 1], theta)
            b = batch[t]
            same = (
                np.array_equal(d.counts[0], b.counts[e])
                and np.array_equal(d.flagged[0], b.flagged[e])
                and d.switch[0] == b.switch[e]
            )
            if not same:
                fail(
                    sw,
                    f"env {e} at step {t} of a batch with reset(mask=...) differs from the "
                    "same env run alone and restarted at the same steps",
                    "envs must be independent; reset(mask) restarts exactly the masked envs",
                )


def _check_nan_conservative(sw: Any, theta: np.ndarray) -> None:
    n = _horizon(sw)
    seq = np.full((n, 1, theta.size), np.nan)
    try:
        out = _run(sw, seq, theta)
    except ConformanceError:
        raise
    except Exception as exc:
        fail(
            sw,
            f"NaN variances raised {type(exc).__name__}: {exc}",
            "count a NaN variance as a crossing (unknown uncertainty is not certainty)",
        )
    if not out[-1].switch[0]:
        fail(
            sw,
            f"{n} steps of NaN variance in every component did not switch",
            "count a NaN variance as a crossing (unknown uncertainty is not certainty)",
        )


def _check_bad_shapes(sw: Any, theta: np.ndarray) -> None:
    a = theta.size
    cases = {
        "theta with one value too many": (np.zeros((2, a)), np.append(theta, 1.0)),
        "a 1-D sigma2": (np.zeros(a), theta),
        "sigma2 with 3 envs after reset(n_envs=2)": (np.zeros((3, a)), theta),
    }
    for what, (s, th) in cases.items():
        sw.reset(n_envs=2)
        try:
            sw.update(s, th)
        except Exception as exc:
            if not str(exc):
                fail(sw, f"{what} raised an error with no message", "say which shape is wrong")
        else:
            fail(
                sw,
                f"{what} was accepted",
                "validate sigma2 (n_envs, A) against reset(n_envs) and theta (A,)",
            )


def check_switcher(make: Callable[[], Any], *, n_components: int = 4, n_envs: int = 3) -> None:
    """Run every switcher check on switchers built by `make()`.

    Args:
        make: zero-argument factory returning a fresh switcher.
        n_components: A, the monitored components fed to it (>= its min_components).
        n_envs: batch size of the batched checks.

    Raises:
        ConformanceError: the first broken rule, with what to fix.
    """
    theta = np.resize(np.asarray(THETA_BASE), n_components)
    sw = make()
    _check_is_switcher(sw)
    _check_update_before_reset(sw, theta)
    _check_quiet(sw, theta, n_envs)
    _check_sustained_high(sw, theta, n_envs)
    _check_determinism(sw, make, theta, n_envs)
    _check_window_length(sw, theta)
    _check_latch(sw, theta)
    _check_flags_follow_settings(sw, theta, n_envs)
    _check_per_env_reset(sw, make, theta)
    _check_nan_conservative(sw, theta)
    _check_bad_shapes(sw, theta)
