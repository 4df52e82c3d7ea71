"""`check_switcher`: the contract every `Switcher` plugin must meet.

It reads what `Switcher` declares: `needs_obs` (a bool: ``update`` then takes ``obs=``) and
`grid_settings` (a tuple of distinct config field names, what ``calibrate --grid`` searches);
and `latch` (a bool, True by default: the Shield hands control back only when it is
False). Checks that need a setting run only when the switcher exposes it as an attribute, as
`PeakWindowSwitcher` does, with peak-window's meaning: `window` (the window holds window + 1
steps), `n_peaks` (a component is flagged exactly when its count reaches it), `min_components`
(the switch fires when that many are flagged), `latch` (held until reset, or following each
step's vote), `burn_in` (the first steps count as below threshold); `stall_steps` (the steps a
stall needs) and `switchers` (a combination's children) only set the horizon of sustained bad
input; `switch_step` must name each env's first switch (-1 if none). A switcher with another
rule should not expose its settings under these names.

A switcher with `needs_obs` gets an observation every step: one whose task potential drops
1 cm per step where the input is "good" (low variance), and one that stands still where it is
"bad" (high variance), so that a progress-based switcher, a variance-based one and any
combination of them face the same verdicts. When a decision has a `score`, the switch before
latching must be exactly ``score >= 1``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ..errors import ConformanceError
from ..interfaces import SwitchDecision, Switcher
from ..layout import GOAL_POS, OBJECT_POS, OBS_DIM, TCP_POS
from ._checks import expect_array, expect_declared, fail

THETA_BASE: tuple[float, ...] = (0.5, 1.0, 2.0, 4.0, 0.25, 3.0, 1.5)
#: the potential of the "good" observation drops this much per step (m)
PROGRESS_PER_STEP_M = 0.01


def _setting(sw: Any, name: str) -> Any:
    value = getattr(sw, name, None)
    return value if isinstance(value, bool | int | np.integer) else None


def _needed_steps(sw: Any) -> int | None:
    """Steps a sustained bad input needs to switch, from the settings the switcher exposes."""
    parts: list[int] = []
    window = _setting(sw, "window")
    if window is not None:
        parts.append(int(window) + 1 + int(_setting(sw, "burn_in") or 0))
    stall = _setting(sw, "stall_steps")
    if stall is not None:
        parts.append(int(stall) + 1)
    children = getattr(sw, "switchers", None)
    if isinstance(children, list | tuple):
        parts += [n for n in (_needed_steps(c) for c in children) if n is not None]
    return max(parts) if parts else None


def _obs_for(good: np.ndarray) -> np.ndarray:
    """`(T, n_envs)` bool -> `(T, n_envs, 29)` observations: progress where True, none else.

    TCP at the object, the object `d` from the goal: the potential is `d`, and it drops by
    PROGRESS_PER_STEP_M at every good step.
    """
    n_steps, n_envs = good.shape
    drops = np.cumsum(good, axis=0) * PROGRESS_PER_STEP_M
    d = PROGRESS_PER_STEP_M * (n_steps + 10) - drops
    obs = np.zeros((n_steps, n_envs, OBS_DIM))
    obs[:, :, 3] = 1.0  # identity quaternion
    obs[:, :, OBJECT_POS.start] = d
    obs[:, :, TCP_POS.start] = d
    obs[:, :, GOAL_POS] = 0.0
    return obs


def _obs_like(seq: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Observations matching a variance sequence: progress at steps whose variance is low."""
    good = np.all(seq < theta, axis=2)
    return _obs_for(good)


def _update(
    sw: Any, sigma2: np.ndarray, theta: np.ndarray, obs: np.ndarray | None = None
) -> SwitchDecision:
    if sw.needs_obs:
        d = sw.update(
            sigma2, theta, obs=obs if obs is not None else _obs_like(sigma2[None], theta)[0]
        )
    else:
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
    if d.score is not None:
        expect_array(sw, d.score, "score", (n,), dtype_kind="f")
        if np.any(np.isnan(d.score)):
            fail(sw, "score contains NaN", "keep the score comparable with 1.0 at every step")
    return d


def _run(
    sw: Any, seq: np.ndarray, theta: np.ndarray, obs: np.ndarray | None = None
) -> list[SwitchDecision]:
    """Reset for `seq`'s envs and feed it (with `obs`, default `_obs_like(seq)`) step by step."""
    sw.reset(n_envs=seq.shape[1])
    if obs is None and sw.needs_obs:
        obs = _obs_like(seq, theta)
    return [_update(sw, s, theta, None if obs is None else obs[t]) for t, s in enumerate(seq)]


def _random_sequence(n_steps: int, n_envs: int, theta: np.ndarray, seed: int) -> np.ndarray:
    """`(n_steps, n_envs, A)` variances, each step above theta with probability 0.6."""
    rng = np.random.default_rng(seed)
    high = rng.random((n_steps, n_envs, theta.size)) < 0.6
    return np.where(high, 3.0, 0.2) * theta


def _random_obs(n_steps: int, n_envs: int, seed: int) -> np.ndarray:
    """`(n_steps, n_envs, 29)` observations that make progress at a random 30 % of the steps."""
    return _obs_for(np.random.default_rng(seed).random((n_steps, n_envs)) < 0.3)


def _check_is_switcher(sw: Any) -> None:
    if not isinstance(sw, Switcher):
        fail(sw, "is not a Switcher", "subclass safechem_core.interfaces.Switcher")
    if not isinstance(sw.needs_obs, bool):
        fail(
            sw,
            f"needs_obs is {sw.needs_obs!r}, not a bool",
            "declare needs_obs = True only when update() takes obs=",
        )
    names = sw.grid_settings
    valid = isinstance(names, tuple) and all(isinstance(n, str) and n for n in names)
    if not valid or len(set(names)) != len(names):
        fail(
            sw,
            f"grid_settings is {names!r}",
            "declare a tuple of distinct config field names, e.g. ('window', 'n_peaks'), or ()",
        )
    expect_declared(sw, "latch", (bool,), "latch is a bool: stay switched until reset")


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


def _check_sustained_high(sw: Any, theta: np.ndarray, n_envs: int, n: int) -> None:
    high = np.ascontiguousarray(np.broadcast_to(10.0 * theta, (n, n_envs, theta.size)))
    out = _run(sw, high, theta)
    if not out[-1].switch.all():
        fail(
            sw,
            f"{n} steps of variance 10x theta in every component (and, with needs_obs, no "
            "task progress) did not switch",
            "flag components whose window is full of crossings and switch when enough are",
        )
    if not sw.needs_obs and not out[-1].flagged.all():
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
    burn_in = int(_setting(sw, "burn_in") or 0)
    seq = np.full((burn_in + int(window) + 3, 1, a), 0.1) * theta
    seq[: burn_in + 1] = 10.0 * theta  # crossings inside the burn-in must not count
    counts = [int(d.counts[0, 0]) for d in _run(sw, seq, theta)]
    inside = f" (after {burn_in} in the burn-in)" if burn_in else ""
    want = [0] * burn_in + [1] * (int(window) + 1) + [0, 0]
    if counts != want:
        fail(
            sw,
            f"one crossing at step {burn_in}{inside} gave counts {counts} (window={window}, "
            f"burn_in={burn_in})",
            f"the window [t - window, t] holds window + 1 = {window + 1} steps and the first "
            f"burn_in steps count as below threshold; expected {want}",
        )


def _check_latch(sw: Any, theta: np.ndarray, n: int) -> None:
    latch = _setting(sw, "latch")
    if latch is None:
        return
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
    out = _run(sw, seq, theta, _random_obs(60, n_envs, seed=12) if sw.needs_obs else None)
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
    obs = _random_obs(40, n_envs, seed=4) if sw.needs_obs else None
    runs = [_run(sw, seq, theta, obs), _run(sw, seq, theta, obs), _run(make(), seq, theta, obs)]
    for other, who in ((runs[1], "after reset() the same instance"), (runs[2], "a fresh one")):
        for t, (a, b) in enumerate(zip(runs[0], other)):
            same = (
                np.array_equal(a.flagged, b.flagged)
                and np.array_equal(a.counts, b.counts)
                and np.array_equal(a.switch, b.switch)
                and _same_score(a.score, b.score)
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
    obs = _random_obs(n_steps, n_envs, seed=9) if sw.needs_obs else None
    sw.reset(n_envs=n_envs)
    batch = []
    for t in range(n_steps):
        if resets[t].any():
            sw.reset(mask=resets[t].copy())
        batch.append(_update(sw, seq[t], theta, None if obs is None else obs[t]))
    for e in range(n_envs):
        alone = make()
        alone.reset(n_envs=1)
        for t in range(n_steps):
            if resets[t, e]:
                alone.reset(n_envs=1)
            d = _update(alone, seq[t, e : e + 1], theta, None if obs is None else obs[t, e : e + 1])
            b = batch[t]
            same = (
                np.array_equal(d.counts[0], b.counts[e])
                and np.array_equal(d.flagged[0], b.flagged[e])
                and d.switch[0] == b.switch[e]
                and _same_score(
                    None if d.score is None else d.score[:1],
                    None if b.score is None else b.score[e : e + 1],
                )
            )
            if not same:
                fail(
                    sw,
                    f"env {e} at step {t} of a batch with reset(mask=...) differs from the "
                    "same env run alone and restarted at the same steps",
                    "envs must be independent; reset(mask) restarts exactly the masked envs",
                )


def _check_reset_mask_clears_the_switch(sw: Any, theta: np.ndarray, n_envs: int, n: int) -> None:
    """A masked reset is a fresh episode: a switched env that is reset must start unswitched
    (a latch kept across reset(mask) would hand the next episode to the backup at step 0)."""
    if n_envs < 2:
        return
    a = theta.size
    bad = np.full((n, n_envs, a), 10.0) * theta
    obs = _obs_like(bad, theta) if sw.needs_obs else None
    out = _run(sw, bad, theta, obs)
    if not np.all(out[-1].switch):
        return  # _check_sustained_high reports this
    mask = np.zeros(n_envs, dtype=bool)
    mask[0] = True
    sw.reset(mask=mask)
    quiet = np.full((n_envs, a), 0.1) * theta
    q_obs = _obs_for(np.ones((1, n_envs), dtype=bool))[0] if sw.needs_obs else None
    d = _update(sw, quiet, theta, q_obs)
    if bool(d.switch[0]):
        fail(
            sw,
            "env 0 was switched, reset(mask=[True, False, ...]) and fed one quiet step, yet it "
            "is still switched",
            "reset(mask) must clear the masked envs' switch, latch and history (it starts a "
            "new episode)",
        )
    if _setting(sw, "latch") and not bool(d.switch[1]):
        fail(
            sw,
            "env 1 (not in the reset mask) lost its latched switch when env 0 was reset",
            "reset(mask) must leave the other envs untouched",
        )


def _check_nan_conservative(sw: Any, theta: np.ndarray, n: int) -> None:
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
            if sw.needs_obs:
                sw.update(s, th, obs=np.zeros((np.shape(s)[0] if np.ndim(s) == 2 else 2, OBS_DIM)))
            else:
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


def _same_score(a: np.ndarray | None, b: np.ndarray | None) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return bool(np.array_equal(a, b))


def _check_obs_required(sw: Any, theta: np.ndarray) -> None:
    if not sw.needs_obs:
        return
    a = theta.size
    cases = {
        "obs=None": None,
        "an observation of 28 floats": np.zeros((2, OBS_DIM - 1)),
        "observations for 3 envs after reset(n_envs=2)": np.zeros((3, OBS_DIM)),
    }
    for what, obs in cases.items():
        sw.reset(n_envs=2)
        try:
            sw.update(np.zeros((2, a)), theta, obs=obs)
        except Exception as exc:
            if not str(exc):
                fail(sw, f"{what} raised an error with no message", "say what obs must be")
        else:
            fail(
                sw,
                f"needs_obs is True but {what} was accepted",
                "validate obs as (n_envs, 29) and refuse a missing one",
            )


def _check_score(sw: Any, theta: np.ndarray, n_envs: int, n: int) -> None:
    """Where a score is given, the un-latched vote is exactly score >= 1."""
    a = theta.size
    bad = np.full((n, n_envs, a), 10.0) * theta
    good = np.full((2 * n + 2, n_envs, a), 0.1) * theta
    rand = _random_sequence(60, n_envs, theta, seed=21)
    seq = np.concatenate([good[:5], bad, good, rand])
    obs = None
    if sw.needs_obs:
        obs = np.concatenate(
            [_obs_like(np.concatenate([good[:5], bad, good]), theta), _random_obs(60, n_envs, 22)]
        )
    out = _run(sw, seq, theta, obs)
    if all(d.score is None for d in out):
        return
    if any(d.score is None for d in out):
        fail(sw, "score is None at some steps only", "give a score at every step or at none")
    latch = _setting(sw, "latch")
    latched = np.zeros(n_envs, dtype=bool)
    for t, d in enumerate(out):
        assert d.score is not None
        vote = d.score >= 1.0
        latched |= vote
        if latch is None:
            wrong = vote & ~d.switch
        else:
            wrong = d.switch != (latched if latch else vote)
        if wrong.any():
            fail(
                sw,
                f"at step {t} score={d.score.tolist()} but switch={d.switch.tolist()} "
                f"(latch={latch})",
                "normalise the score so that the switch fires (before latching) exactly when "
                "score >= 1",
            )


def check_switcher(
    make: Callable[[], Any],
    *,
    n_components: int = 4,
    n_envs: int = 3,
    horizon: int | None = None,
) -> None:
    """Run every switcher check on switchers built by `make()`.

    Args:
        make: zero-argument factory returning a fresh switcher.
        n_components: A, the monitored components fed to it (>= its min_components).
        n_envs: batch size of the batched checks.
        horizon: steps of sustained bad input (variance 10x theta, no task progress) after
            which the switcher must have switched; default from the settings it exposes
            (`window` + 1 + `burn_in`, `stall_steps` + 1, its `switchers`' needs), else 100.

    Raises:
        ConformanceError: the first broken rule, with what to fix.
    """
    theta = np.resize(np.asarray(THETA_BASE), n_components)
    sw = make()
    _check_is_switcher(sw)
    n = horizon if horizon is not None else (_needed_steps(sw) or 100)
    _check_update_before_reset(sw, theta)
    _check_quiet(sw, theta, n_envs)
    _check_sustained_high(sw, theta, n_envs, n)
    _check_score(sw, theta, n_envs, n)
    _check_determinism(sw, make, theta, n_envs)
    _check_window_length(sw, theta)
    _check_latch(sw, theta, n)
    _check_flags_follow_settings(sw, theta, n_envs)
    _check_per_env_reset(sw, make, theta)
    _check_reset_mask_clears_the_switch(sw, theta, n_envs, n)
    _check_nan_conservative(sw, theta, n)
    _check_obs_required(sw, theta)
    _check_bad_shapes(sw, theta)
