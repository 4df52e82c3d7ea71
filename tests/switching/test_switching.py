"""The peak-window switcher against a plain loop written straight from the paper's Eq. 7."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import safechem_core
from safechem_core.errors import ConfigError
from safechem_core.schemas import SwitcherConfig
from safechem_core.switching import PeakWindowSwitcher, detect


def reference(
    sigma2: np.ndarray,
    theta: np.ndarray,
    resets: np.ndarray,
    window: int,
    n_peaks: int,
    min_components: int,
    latch: bool,
    burn_in: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per env, per step t: count j in [max(start + burn_in, t - window), t] with sigma2 >= theta.

    `resets[t, e]` restarts env e just before step t. NaN counts as a crossing, except in the
    first `burn_in` steps of an episode, where nothing does.
    Returns counts (T, n, A), flagged (T, n, A), switch (T, n), first switch step (n,) and
    score (T, n): the min_components-th largest count / n_peaks.
    """
    horizon, n_envs, n_comp = sigma2.shape
    counts = np.zeros((horizon, n_envs, n_comp), dtype=int)
    switch = np.zeros((horizon, n_envs), dtype=bool)
    score = np.zeros((horizon, n_envs))
    first = np.full(n_envs, -1)
    for e in range(n_envs):
        start, switched = 0, False
        for t in range(horizon):
            if resets[t, e]:
                start, switched, first[e] = t, False, -1
            n_flagged = 0
            for i in range(n_comp):
                c = 0
                for j in range(max(start + burn_in, t - window), t + 1):
                    v = sigma2[j, e, i]
                    if np.isnan(v) or v >= theta[i]:
                        c += 1
                counts[t, e, i] = c
                n_flagged += c >= n_peaks
            now = n_flagged >= min_components
            score[t, e] = sorted(counts[t, e], reverse=True)[min_components - 1] / n_peaks
            if now and first[e] < 0:
                first[e] = t - start
            switched = (switched or now) if latch else now
            switch[t, e] = switched
    return counts, counts >= n_peaks, switch, first, score


def random_case(rng: np.random.Generator):
    n_comp = int(rng.integers(1, 6))
    n_envs = int(rng.integers(1, 5))
    horizon = int(rng.integers(1, 40))
    window = int(rng.choice([0, 0, 1, 2, 3, 5, 8, 9, 10, 12]))
    n_peaks = int(rng.choice([1, window + 1, rng.integers(1, window + 2)]))
    min_components = int(rng.integers(1, n_comp + 1))
    latch = bool(rng.integers(0, 2))
    theta = rng.choice([0.0, 0.5, 1.0, 2.0], size=n_comp)
    # values exactly at theta, below, above, zero and NaN
    factor = rng.choice([0.0, 0.5, 1.0, 1.0, 2.0, 3.0], size=(horizon, n_envs, n_comp))
    sigma2 = factor * np.where(theta > 0, theta, 1.0)
    sigma2[rng.random(sigma2.shape) < 0.03] = np.nan
    resets = rng.random((horizon, n_envs)) < 0.06
    resets[0] = False
    burn_in = int(rng.choice([0, 0, 0, 1, 2, 5, 50]))
    return sigma2, theta, resets, window, n_peaks, min_components, latch, burn_in


def test_equals_reference_loop_on_random_sequences() -> None:
    rng = np.random.default_rng(2024)
    n_sequences = 0
    for _ in range(600):
        sigma2, theta, resets, window, n_peaks, min_components, latch, burn_in = random_case(rng)
        ref_counts, ref_flagged, ref_switch, ref_first, ref_score = reference(
            sigma2, theta, resets, window, n_peaks, min_components, latch, burn_in
        )
        cfg = SwitcherConfig(
            window=window, n_peaks=n_peaks, min_components=min_components, latch=latch,
            burn_in=burn_in,
        )  # fmt: skip
        sw = PeakWindowSwitcher(cfg)
        sw.reset(sigma2.shape[1])
        for t in range(sigma2.shape[0]):
            if resets[t].any():
                sw.reset(mask=resets[t])
            d = sw.update(sigma2[t], theta)
            np.testing.assert_array_equal(d.counts, ref_counts[t])
            np.testing.assert_array_equal(d.flagged, ref_flagged[t])
            np.testing.assert_array_equal(d.switch, ref_switch[t])
            assert d.score is not None
            np.testing.assert_array_equal(d.score, ref_score[t])
            assert d.flagged.dtype == np.bool_ and d.switch.dtype == np.bool_
            assert d.counts.dtype.kind == "i"
        np.testing.assert_array_equal(sw.switch_step, ref_first)
        n_sequences += sigma2.shape[1]
    assert n_sequences > 1000


@settings(max_examples=60, deadline=None)
@given(
    st.integers(0, 6).flatmap(
        lambda w: st.tuples(
            st.just(w),
            st.integers(1, w + 1),
            st.lists(
                st.lists(
                    st.sampled_from([0.0, 0.5, 1.0, 2.0, float("nan")]), min_size=3, max_size=3
                ),
                min_size=1,
                max_size=25,
            ),
            st.integers(1, 3),
            st.booleans(),
            st.integers(0, 30),
        )
    )
)
def test_detect_equals_reference(case) -> None:
    window, n_peaks, rows, min_components, latch, burn_in = case
    sigma2 = np.array(rows)
    theta = np.array([1.0, 1.0, 0.5])
    ref_counts, ref_flagged, ref_switch, ref_first, ref_score = reference(
        sigma2[:, None, :],
        theta,
        np.zeros((len(rows), 1), bool),
        window,
        n_peaks,
        min_components,
        latch,
        burn_in,
    )
    cfg = SwitcherConfig(
        window=window, n_peaks=n_peaks, min_components=min_components, latch=latch, burn_in=burn_in
    )
    det = detect(sigma2, theta, cfg)
    np.testing.assert_array_equal(det.counts, ref_counts[:, 0])
    np.testing.assert_array_equal(det.flagged, ref_flagged[:, 0])
    np.testing.assert_array_equal(det.switch, ref_switch[:, 0])
    np.testing.assert_array_equal(det.score, ref_score[:, 0])
    assert det.first_switch == ref_first[0]


@settings(max_examples=80, deadline=None)
@given(
    burn_in=st.integers(0, 12),
    window=st.integers(0, 6),
    horizon=st.integers(1, 20),
    data=st.data(),
)
def test_burn_in_edges(burn_in: int, window: int, horizon: int, data) -> None:
    """Steps < burn_in never count (NaN included); step burn_in is the first that can."""
    sw = PeakWindowSwitcher(window=window, n_peaks=1, min_components=1, burn_in=burn_in)
    sw.reset(1)
    value = data.draw(st.sampled_from([2.0, float("nan")]))
    got = [sw.update(np.array([[value]]), np.ones(1)) for _ in range(horizon)]
    for t, d in enumerate(got):
        assert int(d.counts[0, 0]) == max(0, min(t - burn_in + 1, window + 1))
        assert bool(d.switch[0]) == (t >= burn_in)
        assert d.score is not None and (d.score[0] >= 1.0) == (t >= burn_in)
    want_first = burn_in if horizon > burn_in else -1
    assert sw.switch_step.tolist() == [want_first]
    det = detect(
        np.full((horizon, 1), value), np.ones(1), window=window, n_peaks=1, min_components=1,
        burn_in=burn_in,
    )  # fmt: skip
    assert det.first_switch == want_first


def test_burn_in_restarts_with_each_episode() -> None:
    """A per-env reset starts that env's burn-in again; the other envs are not affected."""
    sw = PeakWindowSwitcher(window=0, n_peaks=1, min_components=1, latch=False, burn_in=2)
    sw.reset(2)
    high = np.full((2, 1), 5.0)
    out = [sw.update(high, np.ones(1)).switch.tolist() for _ in range(3)]
    assert out == [[False, False], [False, False], [True, True]]
    sw.reset(mask=np.array([True, False]))
    out = [sw.update(high, np.ones(1)).switch.tolist() for _ in range(3)]
    assert out == [[False, True], [False, True], [True, True]]
    assert safechem_core.create("switcher", "peak-window", burn_in=3).burn_in == 3
    with pytest.raises(ConfigError, match="burn_in"):
        safechem_core.create("switcher", "peak-window", burn_in=-1)


def test_score_ranks_the_kth_component() -> None:
    sw = PeakWindowSwitcher(window=3, n_peaks=4, min_components=2)
    sw.reset(1)
    theta = np.ones(3)
    for _ in range(2):
        d = sw.update(np.array([[2.0, 2.0, 0.0]]), theta)
    assert d.score is not None and d.score.tolist() == [0.5]  # second-largest count 2 / 4
    for _ in range(2):
        d = sw.update(np.array([[2.0, 2.0, 0.0]]), theta)
    assert d.score is not None and d.score.tolist() == [1.0] and d.switch.tolist() == [True]


def test_detect_batch_with_lengths() -> None:
    rng = np.random.default_rng(5)
    sigma2 = rng.exponential(size=(6, 30, 7))
    theta = np.full(7, 0.8)
    lengths = np.array([30, 0, 5, 12, 20, 29])
    det = detect(sigma2, theta, window=4, n_peaks=3, lengths=lengths)
    for e in range(6):
        one = detect(sigma2[e, : lengths[e]], theta, window=4, n_peaks=3)
        assert det.first_switch[e] == one.first_switch
        np.testing.assert_array_equal(det.counts[e, : lengths[e]], one.counts)
        assert not det.switch[e, lengths[e] :].any()
    with pytest.raises(ConfigError, match="lengths must be 6"):
        detect(sigma2, theta, lengths=np.ones(3, int))
    with pytest.raises(ConfigError, match=r"shape \(T, A\) or \(E, T, A\)"):
        detect(np.ones(5), np.ones(1))


def test_paper_defaults_and_window_holds_w_plus_one_steps() -> None:
    sw = safechem_core.create("switcher", "peak-window")
    assert (sw.window, sw.n_peaks, sw.min_components, sw.latch) == (10, 8, 3, True)
    sw = PeakWindowSwitcher(window=3, n_peaks=4, min_components=1)
    sw.reset(1)
    # four crossings at steps 0..3 fill the 4-step window exactly; step 4 drops step 0
    outs = [sw.update(np.array([[v]]), np.array([1.0])) for v in [1.0, 1.0, 1.0, 1.0, 0.0]]
    assert [int(o.counts[0, 0]) for o in outs] == [1, 2, 3, 4, 3]
    assert [bool(o.flagged[0, 0]) for o in outs] == [False, False, False, True, False]
    assert sw.switch_step.tolist() == [3]
    assert outs[-1].switch.tolist() == [True]  # latched


def test_latch_off_releases_and_switch_step_is_kept() -> None:
    sw = PeakWindowSwitcher(window=0, n_peaks=1, min_components=2, latch=False)
    sw.reset(1)
    seq = [[2, 2], [2, 0], [0, 0], [2, 2]]
    got = [bool(sw.update(np.array([s], float), np.ones(2)).switch[0]) for s in seq]
    assert got == [True, False, False, True]
    assert sw.switch_step.tolist() == [0]


def test_reset_without_n_envs_keeps_or_infers_batch_size() -> None:
    sw = PeakWindowSwitcher(window=1, n_peaks=1, min_components=1)
    sw.reset()
    assert sw.n_envs is None
    sw.update(np.ones((3, 2)), np.zeros(2))
    assert sw.n_envs == 3 and sw.switched.all()
    sw.reset()
    assert sw.n_envs == 3 and not sw.switched.any() and sw.steps.tolist() == [0, 0, 0]
    sw.update(np.zeros((3, 4)), np.ones(4))  # a full reset may change the components


def test_input_errors_are_clear() -> None:
    sw = PeakWindowSwitcher(window=2, n_peaks=2, min_components=2)
    with pytest.raises(ConfigError, match=r"update\(\) called before reset\(\)"):
        sw.update(np.zeros((1, 3)), np.ones(3))
    with pytest.raises(ConfigError, match="before the batch size is known"):
        sw.reset(mask=np.ones(2, bool))
    sw.reset(2)
    with pytest.raises(ConfigError, match=r"theta must have shape \(3,\)"):
        sw.update(np.zeros((2, 3)), np.ones(4))
    with pytest.raises(ConfigError, match=r"sigma2 must have shape \(n_envs, A\)"):
        sw.update(np.zeros(3), np.ones(3))
    with pytest.raises(ConfigError, match=r"sigma2 has 5 envs but the switcher was reset for 2"):
        sw.update(np.zeros((5, 3)), np.ones(3))
    sw.update(np.zeros((2, 3)), np.ones(3))
    with pytest.raises(ConfigError, match="sigma2 has 4 components but earlier steps had 3"):
        sw.update(np.zeros((2, 4)), np.ones(4))
    with pytest.raises(ConfigError, match="theta contains NaN"):
        sw.update(np.zeros((2, 3)), np.array([1.0, np.nan, 1.0]))
    with pytest.raises(ConfigError, match=r"bool array of shape \(2,\)"):
        sw.reset(mask=np.array([1, 0]))
    with pytest.raises(ConfigError, match="a mask cannot change the batch size"):
        sw.reset(n_envs=3, mask=np.ones(2, bool))
    with pytest.raises(ConfigError, match="n_envs must be an integer >= 1"):
        sw.reset(0)
    sw = PeakWindowSwitcher(min_components=3)
    sw.reset(1)
    with pytest.raises(ConfigError, match="min_components=3 but only 2 components"):
        sw.update(np.zeros((1, 2)), np.ones(2))
    with pytest.raises(ConfigError, match="n_peaks=5 can never be reached"):
        PeakWindowSwitcher(window=3, n_peaks=5)


def test_the_config_model_is_the_one_source_of_the_settings() -> None:
    cfg = SwitcherConfig(window=4, n_peaks=2, burn_in=1)
    assert PeakWindowSwitcher(cfg).config is cfg
    assert PeakWindowSwitcher().config == SwitcherConfig()  # the model's defaults, no others
    assert PeakWindowSwitcher(window=4, n_peaks=2, burn_in=1).config == cfg
    assert PeakWindowSwitcher.from_config(cfg).config is cfg
    assert safechem_core.create("switcher", "peak-window", window=4, n_peaks=2).window == 4
    with pytest.raises(ConfigError, match=r"config is 10 \(int\), not a SwitcherConfig.*window="):
        PeakWindowSwitcher(10)  # type: ignore[arg-type]  # the old positional window
    with pytest.raises(ConfigError, match=r"got a config and the fields \['window'\]"):
        PeakWindowSwitcher(cfg, window=3)
    with pytest.raises(ConfigError, match="window"):
        PeakWindowSwitcher(windw=3)  # a typo is an error, not a default
