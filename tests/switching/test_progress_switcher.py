"""The ``progress`` switcher against a plain loop over `progress_steps`, and in the Shield."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import safechem_core
from safechem_core.errors import ConfigError
from safechem_core.layout import CONTROL_HZ, OBS_DIM
from safechem_core.progress import ProgressRatchet, progress_steps, task_potential
from safechem_core.schemas import ProgressSwitcherConfig, Thresholds
from safechem_core.shield import Shield
from safechem_core.switching import ProgressSwitcher, stall_steps
from safechem_core.testing.doubles import ToyBackup, ToyEstimator, ToyTaskEnv
from tests.switching.switching_helpers import obs_with_potential, random_potential


def reference(
    potential: np.ndarray, resets: np.ndarray, min_progress_m: float, stall: int, latch: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per env, per episode: `progress_steps` on the episode so far, then the stall rule.

    Returns score (T, n), switch (T, n) and the first switch step (n,).
    """
    horizon, n_envs = potential.shape
    score = np.zeros((horizon, n_envs))
    switch = np.zeros((horizon, n_envs), dtype=bool)
    first = np.full(n_envs, -1)
    for e in range(n_envs):
        start, switched = 0, False
        for t in range(horizon):
            if resets[t, e]:
                start, switched, first[e] = t, False, -1
            made = progress_steps(potential[start : t + 1, e], min_progress_m)
            last = int(np.flatnonzero(made)[-1])
            stalled = (t - start) - last
            now = stalled >= stall
            if now and first[e] < 0:
                first[e] = t - start
            switched = (switched or now) if latch else now
            score[t, e] = stalled / stall
            switch[t, e] = switched
    return score, switch, first


def test_equals_reference_loop_on_random_walks() -> None:
    rng = np.random.default_rng(14)
    for _ in range(150):
        horizon, n_envs = int(rng.integers(1, 60)), int(rng.integers(1, 4))
        stall_s = float(rng.choice([0.02, 0.05, 0.1, 0.2]))
        latch = bool(rng.integers(0, 2))
        p = random_potential(rng, horizon, n_envs)
        resets = rng.random((horizon, n_envs)) < 0.05
        resets[0] = False
        cfg = ProgressSwitcherConfig(stall_s=stall_s, latch=latch)
        sw = ProgressSwitcher(cfg)
        ref_score, ref_switch, ref_first = reference(
            p, resets, cfg.min_progress_m, sw.stall_steps, latch
        )
        sw.reset(n_envs)
        theta = np.ones(2)
        for t in range(horizon):
            if resets[t].any():
                sw.reset(mask=resets[t])
            d = sw.update(np.zeros((n_envs, 2)), theta, obs=obs_with_potential(p[t]))
            assert d.score is not None
            np.testing.assert_array_equal(d.score, ref_score[t])
            np.testing.assert_array_equal(d.switch, ref_switch[t])
            assert not d.flagged.any() and not d.counts.any()
        np.testing.assert_array_equal(sw.switch_step, ref_first)


@settings(max_examples=100, deadline=None)
@given(
    st.lists(
        st.one_of(st.floats(0.0, 2.0, allow_nan=False), st.just(float("nan"))),
        min_size=1,
        max_size=40,
    ),
    st.sampled_from([0.0, 0.005, 0.01]),
)
def test_ratchet_equals_progress_steps(values: list[float], min_progress_m: float) -> None:
    p = np.array(values)
    r = ProgressRatchet(1, min_progress_m)
    since = [int(r.push(p[t : t + 1])[0]) for t in range(p.size)]
    made = progress_steps(p, min_progress_m)
    last = np.maximum.accumulate(np.where(made, np.arange(p.size), 0))
    assert since == (np.arange(p.size) - last).tolist()


def test_stall_steps_at_50_hz() -> None:
    assert CONTROL_HZ == 50.0
    assert stall_steps(3.0) == 150  # 3.0 / 0.02 is 150.00000000000003 in floats
    assert stall_steps(0.02) == 1 and stall_steps(0.001) == 1 and stall_steps(0.03) == 2
    sw = safechem_core.create("switcher", "progress")
    assert (sw.stall_steps, sw.config.min_progress_m, sw.latch, sw.needs_obs) == (
        150,
        0.005,
        True,
        True,
    )


def test_fires_exactly_after_stall_s_without_progress() -> None:
    sw = safechem_core.create("switcher", "progress", stall_s=0.1)  # 5 steps
    sw.reset(2)
    # env 0 progresses 1 cm per step; env 1 stops after step 2
    p = np.stack([1.0 - 0.01 * np.arange(12), np.r_[1.0, 0.99, 0.98, np.full(9, 0.98)]], axis=1)
    out = [sw.update(np.zeros((2, 3)), np.ones(3), obs=obs_with_potential(p[t])) for t in range(12)]
    assert [bool(d.switch[0]) for d in out] == [False] * 12
    assert [bool(d.switch[1]) for d in out] == [False] * 7 + [True] * 5
    assert out[6].score is not None and out[6].score[1] == pytest.approx(0.8)
    assert sw.switch_step.tolist() == [-1, 7]


def test_obs_errors_are_clear() -> None:
    sw = ProgressSwitcher()
    with pytest.raises(ConfigError, match=r"update\(\) called before reset\(\)"):
        sw.update(np.zeros((1, 3)), np.ones(3), obs=np.zeros((1, OBS_DIM)))
    sw.reset(2)
    with pytest.raises(ConfigError, match=r"needs the observation \(obs=...\)"):
        sw.update(np.zeros((2, 3)), np.ones(3))
    with pytest.raises(ConfigError, match=r"obs must have shape \(2, 29\)"):
        sw.update(np.zeros((2, 3)), np.ones(3), obs=np.zeros((2, 28)))
    with pytest.raises(ConfigError, match="min_progress_m"):
        safechem_core.create("switcher", "progress", min_progress_m=0.0)
    with pytest.raises(ConfigError, match="stall_s"):
        safechem_core.create("switcher", "progress", stall_s=0)


def test_the_shield_passes_obs_to_a_switcher_that_needs_it() -> None:
    """A toy expert that never moves stalls: the progress switcher hands over to the backup."""

    class Frozen(ToyEstimator):
        def predict(self, obs):  # the mean action holds the current joints
            out = super().predict(obs)
            action = out.action.copy()
            action[:, :7] = obs[:, 9:16]
            return type(out)(action, out.sigma2, out.member_actions)

    thr = Thresholds(
        quantiles=[0.95],
        components=list(range(7)),
        theta=[[1.0] * 7],  # far above the toy's variance: only progress can switch
        n_samples=[1] * 7,
    )
    env = ToyTaskEnv(n_envs=2, seed=0)
    shield = Shield(
        Frozen(n_members=3),
        safechem_core.create("switcher", "progress", stall_s=0.2),
        ToyBackup(),
        thr,
    )
    obs, _ = env.reset(seed=0)
    shield.reset(2)
    steps = []
    for _ in range(30):
        action, info = shield.step(obs, env.task_state())
        steps.append(info.switch_step.copy())
        obs, *_ = env.step(action)
    assert steps[-1].tolist() == [10, 10]  # stall_s = 0.2 s is 10 steps at 50 Hz
    assert task_potential(obs).shape == (2,)
    assert not any(info.fault)


class Recorder(ProgressSwitcher):
    """Records the observation the Shield passes; optionally raises."""

    def __init__(self, explode: bool = False) -> None:
        super().__init__(ProgressSwitcherConfig(stall_s=10.0))
        self.explode = explode
        self.seen: list[np.ndarray] = []

    def update(self, sigma2, theta, obs=None):  # type: ignore[no-untyped-def]
        self.seen.append(np.array(obs))
        if self.explode:
            raise RuntimeError("boom")
        return super().update(sigma2, theta, obs=obs)


def _quiet_thresholds() -> Thresholds:
    return Thresholds(
        quantiles=[0.95], components=list(range(7)), theta=[[1.0] * 7], n_samples=[1] * 7
    )


def test_the_shield_gives_obs_only_to_switchers_that_need_it() -> None:
    env = ToyTaskEnv(n_envs=2, seed=1)
    rec = Recorder()
    shield = Shield(ToyEstimator(n_members=3), rec, ToyBackup(), _quiet_thresholds())
    obs, _ = env.reset(seed=1)
    shield.reset(2)
    sent = []
    for _ in range(3):
        sent.append(obs.copy())
        action, info = shield.step(obs, env.task_state())
        obs, *_ = env.step(action)
    assert len(rec.seen) == 3
    for got, want in zip(rec.seen, sent):
        np.testing.assert_array_equal(got, want)
    # a switcher without needs_obs has update(sigma2, theta): passing obs would raise
    plain = safechem_core.create("switcher", "peak-window")
    shield = Shield(ToyEstimator(n_members=3), plain, ToyBackup(), _quiet_thresholds())
    obs, _ = env.reset(seed=1)
    shield.reset(2)
    _, info = shield.step(obs, env.task_state())
    assert not any(info.fault) and not info.switched.any()


def test_a_raising_obs_switcher_hands_over_to_the_backup() -> None:
    env = ToyTaskEnv(n_envs=2, seed=2)
    shield = Shield(
        ToyEstimator(n_members=3), Recorder(explode=True), ToyBackup(), _quiet_thresholds()
    )
    obs, _ = env.reset(seed=2)
    shield.reset(2)
    _, info = shield.step(obs, env.task_state())
    assert info.switched.all() and info.source == ["backup", "backup"]
    assert all(f is not None and "switcher raised RuntimeError: boom" in f for f in info.fault)
