"""``signal-per-step``: each test step's sigma2 against the successful calibration episodes'
median at the same step, so an episode's score does not grow because it is short (the plain
``signal``, the mean over the episode, does: the members disagree most in the first steps), nor
because it runs on after the successes have ended."""

from __future__ import annotations

import numpy as np
import pytest

from safechem_core.pipeline import traces as traces_mod  # its TestTraces is not a test class
from safechem_core.pipeline.detection import (
    MIN_REFERENCE_EPISODES,
    per_step_signal,
    step_reference,
)


def _profile(n: int, scale: float = 1.0) -> np.ndarray:
    """A start transient as the members' LSTM gives: high at step 0, flat later; 2 components."""
    t = np.arange(n, dtype=np.float64)[:, None]
    return scale * (1e-6 + 2e-5 / (t + 1.0)) * np.ones((1, 2))


def _traces(episodes: list[np.ndarray], success: list[bool]) -> traces_mod.TestTraces:
    n = len(episodes)
    return traces_mod.TestTraces(
        seed=np.arange(n), success=np.array(success), violation=~np.array(success),
        length=np.array([e.shape[0] for e in episodes]), sigma2=episodes, obs=[None] * n,
    )  # fmt: skip


def test_the_reference_is_the_per_step_median_of_the_successes_still_running() -> None:
    rng = np.random.default_rng(0)
    succ = [_profile(n) * rng.uniform(0.5, 1.5) for n in (40, 50, 60, 70, 80, 90)]
    fail = [_profile(45, scale=100.0)]  # a failure never enters the reference
    ref = step_reference(succ + fail, [True] * 6 + [False], [0, 1])
    assert ref is not None
    assert ref.shape == (50, 2)  # the 5th-longest success: 5 still run up to step 49
    assert ref[10] == pytest.approx(np.median([e[10] for e in succ], axis=0))
    assert ref[45] == pytest.approx(np.median([e[45] for e in succ if e.shape[0] > 45], axis=0))
    few = step_reference(succ[: MIN_REFERENCE_EPISODES - 1], [True] * 4, [0, 1])
    assert few is None


def test_the_reference_ends_where_half_of_many_successes_have_ended() -> None:
    lengths = range(100, 300, 10)  # 20 successes: 10 still run up to step 199
    ref = step_reference([_profile(n) for n in lengths], [True] * 20, [0, 1])
    assert ref is not None and ref.shape == (200, 2)


def test_an_episode_that_runs_on_past_the_successes_does_not_score_for_it() -> None:
    succ = [_profile(n) for n in (100, 100, 102, 104, 106, 108)]
    ref = step_reference(succ, [True] * 6, [0, 1])
    assert ref is not None
    # a timeout: success-like while the successes run, then hovering with 10x their variance
    # (PyBullet insertion's timeouts ranked at 0.997 that way when their late steps counted)
    timeout = np.vstack([_profile(100), 10.0 * np.tile(_profile(100)[-1], (300, 1))])
    traces = _traces([timeout, _profile(100)], [False, True])
    assert per_step_signal(traces, ref, [0, 1]) == pytest.approx([1.0, 1.0])


def test_a_short_success_like_episode_scores_as_a_long_one() -> None:
    succ = [_profile(300) for _ in range(6)]
    ref = step_reference(succ, [True] * 6, [0, 1])
    assert ref is not None
    short, long_ = _profile(30), _profile(300)  # both exactly success-like, one ends early
    traces = _traces([short, long_], [False, True])
    per_step = per_step_signal(traces, ref, [0, 1])
    assert per_step == pytest.approx([1.0, 1.0])
    plain = [float(np.mean(e)) for e in (short, long_)]  # the plain signal's score
    assert plain[0] > 2 * plain[1]  # the confound the per-step score removes


def test_a_raised_variance_scores_higher_whatever_the_length() -> None:
    succ = [_profile(200) for _ in range(5)]
    ref = step_reference(succ, [True] * 5, [0, 1])
    assert ref is not None
    raised = _profile(250, scale=3.0)  # longer than the reference: scored on its first 200
    traces = _traces([raised, _profile(20)], [False, True])
    assert per_step_signal(traces, ref, [0, 1]) == pytest.approx([3.0, 1.0], rel=0.01)
