"""The Shield loop on the reference doubles: switching, and every runtime fault."""

from __future__ import annotations

import threading
from collections.abc import Iterator

import numpy as np
import pytest

import safechem_core
from safechem_core.errors import CheckpointError, ConfigError
from safechem_core.interfaces import EstimatorOutput, TaskState
from safechem_core.schemas import Thresholds
from safechem_core.shield import Shield, ShieldInfo
from safechem_core.testing.doubles import ToyBackup, ToyEstimator, ToyTaskEnv

N = 4
THETA = 1e-4  # sigma2 is ~1e-6 at the default spread, ~1e-2 at spread 0.1


def thresholds(estimator_key: str | None = None) -> Thresholds:
    return Thresholds(
        quantiles=[0.95],
        components=list(range(7)),
        theta=[[THETA] * 7],
        bandwidths=[1e-5] * 7,
        n_samples=[100] * 7,
        estimator_key=estimator_key,
    )


def make_shield(
    estimator: ToyEstimator | None = None, backup: ToyBackup | None = None, **kw: object
) -> Shield:
    switcher = safechem_core.create("switcher", "peak-window", window=10, n_peaks=8)
    return Shield(
        estimator or ToyEstimator(n_members=5),
        switcher,
        backup or ToyBackup(),
        kw.pop("thr", thresholds()),
        **kw,
    )  # type: ignore[arg-type]


def run(
    shield: Shield, env: ToyTaskEnv, steps: int = 120, seed: int = 0
) -> tuple[list[ShieldInfo], np.ndarray, list[np.ndarray]]:
    obs, _ = env.reset(seed=seed)
    shield.reset(env.n_envs)
    infos, actions = [], []
    success = np.zeros(env.n_envs, dtype=bool)
    for _ in range(steps):
        action, info = shield.step(obs, env.task_state())
        infos.append(info)
        actions.append(action)
        obs, _, _, _, env_info = env.step(action)
        success |= env_info["success"]
    return infos, success, actions


def test_confident_policy_acts_alone_and_succeeds() -> None:
    infos, success, _ = run(make_shield(), ToyTaskEnv(n_envs=N, seed=0))
    assert all(s == "learned" for i in infos for s in i.source)
    assert np.all(infos[-1].switch_step == -1)
    assert success.all()
    assert infos[0].sigma2.shape == (N, 7) and np.all(infos[0].sigma2 < THETA)


def test_sustained_uncertainty_switches_at_the_window_rule() -> None:
    # env 0 becomes unsure from step 10 on: 8 crossings in the window -> switch at step 17
    def spread(obs: np.ndarray, step: np.ndarray) -> np.ndarray:
        s = np.full(obs.shape[0], 1e-3)
        s[0] = 0.1 if step[0] >= 10 else 1e-3
        return s

    infos, success, _ = run(
        make_shield(ToyEstimator(n_members=5, spread_fn=spread)), ToyTaskEnv(n_envs=N, seed=0)
    )
    last = infos[-1]
    assert last.switch_step.tolist() == [17, -1, -1, -1]
    assert [i.source[0] for i in infos[16:19]] == ["learned", "backup", "backup"]
    assert infos[17].phase[0] is not None and infos[17].flagged[0].sum() >= 3
    assert all(i.source[1] == "learned" for i in infos)
    assert success.all()  # the backup finished env 0's task


def test_a_spike_shorter_than_n_peaks_does_not_switch() -> None:
    def spread(obs: np.ndarray, step: np.ndarray) -> np.ndarray:
        return np.where((step >= 10) & (step < 17), 0.1, 1e-3)  # 7 < n_peaks = 8

    infos, _, _ = run(
        make_shield(ToyEstimator(n_members=5, spread_fn=spread)), ToyTaskEnv(n_envs=N, seed=0)
    )
    assert np.all(infos[-1].switch_step == -1)


class FaultyEstimator(ToyEstimator):
    """Misbehaves at `at_step` in the way `mode` names."""

    def __init__(self, mode: str, at_step: int = 5, env: int | None = None) -> None:
        super().__init__(n_members=5)
        self.mode, self.at_step, self.env = mode, at_step, env
        self.calls = 0
        self.release = threading.Event()

    def predict(self, obs: np.ndarray) -> EstimatorOutput:
        self.calls += 1
        out = super().predict(obs)
        if self.calls - 1 != self.at_step:
            return out
        rows = slice(None) if self.env is None else self.env
        if self.mode == "raise":
            raise RuntimeError("CUDA error: device lost")
        if self.mode == "nan_action":
            a = out.action.copy()
            a[rows] = np.nan
            return EstimatorOutput(a, out.sigma2, out.member_actions)
        if self.mode == "nan_sigma2":
            s = out.sigma2.copy()
            s[rows, 2] = np.nan
            return EstimatorOutput(out.action, s, out.member_actions)
        if self.mode == "shape":
            return EstimatorOutput(out.action[:, :5], out.sigma2, out.member_actions)
        if self.mode == "hang":
            self.release.wait(10.0)  # a stuck call: released by the test's teardown
            return out
        raise AssertionError(self.mode)


@pytest.fixture
def hanging() -> Iterator[FaultyEstimator]:
    est = FaultyEstimator("hang", at_step=3)
    yield est
    est.release.set()


@pytest.mark.parametrize(
    ("mode", "env", "expected"),
    [
        ("raise", None, "estimator raised RuntimeError: CUDA error"),
        ("nan_action", 1, "estimator returned NaN or inf"),
        ("nan_sigma2", 2, "estimator returned NaN or inf"),
        ("shape", None, "estimator action has shape (4, 5)"),
    ],
)
def test_estimator_faults_hand_over_to_the_backup(
    mode: str, env: int | None, expected: str
) -> None:
    infos, success, actions = run(make_shield(FaultyEstimator(mode, 5, env)), ToyTaskEnv(n_envs=N))
    affected = list(range(N)) if env is None else [env]
    at = infos[5]
    for i in range(N):
        if i in affected:
            assert at.source[i] == "backup" and expected in str(at.fault[i])
            assert at.switch_step[i] == 5
        else:
            assert at.source[i] == "learned" and at.fault[i] is None
    assert all(np.all(np.isfinite(a)) for a in actions)  # NaN never reaches the robot
    assert success.all()  # the backup finished from wherever the robot was


def test_estimator_overrunning_its_budget_is_cut_off(hanging: FaultyEstimator) -> None:
    shield = make_shield(hanging, step_budget_s=0.05)
    infos, success, _ = run(shield, ToyTaskEnv(n_envs=N), steps=100)
    shield.close()
    assert all(s == "learned" for s in infos[2].source)
    assert all(s == "backup" for s in infos[3].source)
    assert "overran its step budget" in str(infos[3].fault[0])
    assert 0.05 <= infos[3].estimator_time_s < 5.0  # the step returned at the budget
    assert infos[4].estimator_time_s == 0.0  # latched: the hung estimator is not called again
    assert success.all()


def test_bad_observations() -> None:
    env = ToyTaskEnv(n_envs=N)
    obs, _ = env.reset(seed=0)
    shield = make_shield()
    shield.reset(N)
    bad = obs.copy()
    bad[1, 4] = np.nan
    action, info = shield.step(bad, env.task_state())
    assert info.source == ["learned", "backup", "learned", "learned"]
    assert "observation contains NaN" in str(info.fault[1])
    shield.reset(N)
    action, info = shield.step(obs[:, :20], env.task_state())
    assert info.source == ["backup"] * N and "observation has shape (4, 20)" in str(info.fault[0])
    assert np.all(np.isfinite(action))


class BrokenBackup(ToyBackup):
    def act(self, state: TaskState, obs: np.ndarray, mask: np.ndarray | None = None):  # type: ignore[no-untyped-def]
        raise RuntimeError("IPOPT failed")


def test_backup_failure_commands_a_safe_hold() -> None:
    env = ToyTaskEnv(n_envs=N)
    shield = make_shield(FaultyEstimator("raise", at_step=5), BrokenBackup())
    infos, _, actions = run(shield, env, steps=12)
    state = env.task_state()
    assert infos[5].source == ["hold"] * N
    assert "safe stop: backup raised RuntimeError: IPOPT failed" in str(infos[5].fault[0])
    # hold = current joint positions, gripper unchanged
    np.testing.assert_allclose(actions[-1][:, :7], state.joint_pos)
    np.testing.assert_allclose(actions[-1][:, 7], state.finger_pos.sum(axis=1))
    assert all(s == "hold" for s in infos[-1].source)


def test_masked_reset_returns_env_to_the_learned_policy() -> None:
    env = ToyTaskEnv(n_envs=N)
    shield = make_shield(FaultyEstimator("raise", at_step=2))
    run(shield, env, steps=4)
    mask = np.array([True, False, False, False])
    env.reset(mask=mask)
    shield.reset(mask=mask)
    _, info = shield.step(env._obs(), env.task_state())
    assert info.source == ["learned", "backup", "backup", "backup"]
    assert info.switch_step[0] == -1 and info.fault[0] is None and info.step[0] == 0


def test_disabled_shield_never_switches_on_uncertainty() -> None:
    est = ToyEstimator(n_members=5, spread_fn=lambda obs, step: np.full(obs.shape[0], 0.1))
    infos, _, _ = run(make_shield(est, disabled=True), ToyTaskEnv(n_envs=N), steps=30)
    assert all(s == "learned" for i in infos for s in i.source)


def test_thresholds_from_another_checkpoint_are_refused() -> None:
    est = ToyEstimator(n_members=5)
    est.estimator_key = "aa" * 32
    with pytest.raises(CheckpointError, match="recalibrate"):
        make_shield(est, thr=thresholds("bb" * 32))
    make_shield(est, thr=thresholds("aa" * 32))  # the right one is accepted


def test_config_errors() -> None:
    with pytest.raises(ConfigError, match=r"q=0.99 was not calibrated"):
        make_shield(quantile=0.99)
    with pytest.raises(ConfigError, match="differ from the thresholds' components"):
        make_shield(components=[0, 1, 2])
    with pytest.raises(ConfigError, match="step_budget_s"):
        make_shield(step_budget_s=-1.0)


def test_an_estimator_hung_for_good_does_not_keep_the_process_alive() -> None:
    import subprocess
    import sys

    code = """
import threading, numpy as np, safechem_core
from safechem_core.shield import Shield
from safechem_core.schemas import Thresholds
from safechem_core.testing.doubles import ToyBackup, ToyEstimator, ToyTaskEnv

class Stuck(ToyEstimator):
    def predict(self, obs):
        threading.Event().wait()  # never returns

thr = Thresholds(quantiles=[0.95], components=list(range(7)), theta=[[1e-4] * 7],
                 bandwidths=[1e-5] * 7, n_samples=[9] * 7)
env = ToyTaskEnv(n_envs=1, seed=0)
obs, _ = env.reset(seed=0)
switcher = safechem_core.create("switcher", "peak-window")
shield = Shield(Stuck(n_members=3), switcher, ToyBackup(), thr, step_budget_s=0.05)
shield.reset(1)
_, info = shield.step(obs, env.task_state())
print(info.source[0])
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "backup"
