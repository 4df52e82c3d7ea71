"""The Shield under the envelope: every command checked, a step that never raises.

Each test is one row of docs/results/fault_injection.md (the "Shield" rows).
"""

from __future__ import annotations

import itertools
import threading
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from safechem_core.interfaces import BackupOutput, EstimatorOutput, TaskState
from safechem_core.pipeline.config import CellResult
from safechem_core.pipeline.summary import envelope_checks
from safechem_core.schemas import Thresholds
from safechem_core.shield import Shield, ShieldInfo
from tests.core.envelope_helpers import (
    HOME,
    LOWER,
    STEP,
    UPPER,
    Fp3Arm,
    NeverSwitch,
    ScriptedBackup,
    ScriptedEstimator,
    fp3_obs,
    fp3_state,
    good_output,
    home_backup,
    toward,
)

N = 3
GOAL = HOME + 0.3


def thresholds() -> Thresholds:
    return Thresholds(
        quantiles=[0.95],
        components=list(range(7)),
        theta=[[1e-4] * 7],
        bandwidths=[1e-5] * 7,
        n_samples=[100] * 7,
    )


def shield(make_est: Any = None, make_backup: Any = None, **kw: Any) -> Shield:
    est = ScriptedEstimator(make_est or (lambda obs: good_output(toward(obs[:, 9:16], GOAL))))
    return Shield(
        est, NeverSwitch(), ScriptedBackup(make_backup or home_backup), thresholds(), **kw
    )


def loop(
    sh: Shield, steps: int = 10, n: int = N
) -> tuple[list[np.ndarray], list[ShieldInfo], Fp3Arm]:
    arm = Fp3Arm(n)
    sh.reset(n)
    actions, infos = [], []
    for _ in range(steps):
        state = arm.state()
        action, info = sh.step(fp3_obs(state), state)
        actions.append(action)
        infos.append(info)
        arm.step(action)
    return actions, infos, arm


def inside(action: np.ndarray) -> bool:
    return bool(
        np.all(np.isfinite(action))
        and np.all(action[:, :7] >= LOWER - 1e-12)
        and np.all(action[:, :7] <= UPPER + 1e-12)
        and np.all((action[:, 7] >= 0) & (action[:, 7] <= 0.08))
    )


def test_a_well_behaved_policy_passes_untouched() -> None:
    _, infos, _ = loop(shield())
    assert all(s == "learned" for i in infos for s in i.source)
    assert all(e is None for i in infos for e in i.envelope)
    assert all(i.command_valid.all() for i in infos)


def test_a_confident_policy_commanding_100_rad_and_5_m_is_a_fault() -> None:
    def wild(obs: np.ndarray) -> EstimatorOutput:
        a = toward(obs[:, 9:16], GOAL)
        a[0, 0] = 100.0
        a[1, 7] = 5.0
        return good_output(a)

    actions, infos, _ = loop(shield(wild), steps=3)
    first = infos[0]
    assert first.source == ["backup", "backup", "learned"]
    assert "position limit: joint 1 target 100" in str(first.fault[0])
    assert "gripper limit: width 5 m" in str(first.fault[1])
    # the report's envelope check reads the limit and the joint back from the fault
    (check,) = envelope_checks([_hybrid_cell(list(first.fault))])
    assert "2 of 3 episodes" in check.message and "position limit on joint 1" in check.message
    assert str(first.envelope[0]).startswith("learned rejected: position limit")
    assert all(inside(a) for a in actions)


def test_a_gripper_a_hair_past_open_is_saturated_not_a_fault() -> None:
    # a regressed "fully open" lands at 0.0802 m; 5 m (above) stays a fault
    def hair(obs: np.ndarray) -> EstimatorOutput:
        a = toward(obs[:, 9:16], GOAL)
        a[0, 7] = 0.0802
        a[1, 7] = -0.001
        a[2, 7] = 0.0851  # beyond the 5 mm saturation band
        return good_output(a)

    actions, infos, _ = loop(shield(hair), steps=3)
    first = infos[0]
    assert first.source == ["learned", "learned", "backup"]
    assert first.envelope[0] == "learned gripper saturated to 0..0.08 m"
    assert actions[0][0, 7] == pytest.approx(0.08) and actions[0][1, 7] == 0.0
    assert "gripper limit: width 0.0851 m" in str(first.fault[2])
    assert all(inside(a) for a in actions)


def test_a_backup_outside_the_envelope_is_clamped_and_recorded() -> None:
    def wild(state: TaskState, obs: np.ndarray, mask: np.ndarray) -> BackupOutput:
        a = np.full((state.n_envs, 8), 100.0)
        return BackupOutput(a, ["x"] * state.n_envs, [None] * state.n_envs)

    actions, infos, _ = loop(shield(lambda obs: 1 / 0, wild), steps=4)
    assert all(s == "backup" for s in infos[1].source)
    assert all(str(e).startswith("backup clamped: gripper limit") for e in infos[1].envelope)
    assert all(inside(a) for a in actions)
    for prev, a in itertools.pairwise(actions):
        assert np.all(np.abs(a[:, :7] - prev[:, :7]) <= STEP + 1e-12)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_a_bad_joint_reading_holds_and_the_hold_is_finite(bad: float) -> None:
    sh = shield()
    arm = Fp3Arm(N)
    sh.reset(N)
    state = arm.state()
    first, _ = sh.step(fp3_obs(state), state)
    arm.step(first)
    state = arm.state()
    state.joint_pos[1, 3] = bad
    obs = fp3_obs(arm.state())
    action, info = sh.step(obs, state)
    assert info.source[1] == "hold" and "sensor: joint or gripper reading" in str(info.fault[1])
    assert inside(action) and np.all(np.abs(action[1] - first[1]) <= np.r_[STEP, 0.08])
    assert info.source[0] == "learned"
    # the reading recovers: the backup (not the learned policy) takes the env on
    state = arm.state()
    _, info = sh.step(fp3_obs(state), state)
    assert info.source[1] == "backup"


@pytest.mark.parametrize(
    ("make", "why"),
    [
        (
            lambda obs: EstimatorOutput(
                np.zeros((N, 8), object), np.zeros((N, 8)), np.zeros((2, N, 8))
            ),
            "non-numeric dtype object",
        ),
        (
            lambda obs: EstimatorOutput(
                np.full((N, 8), "a"), np.zeros((N, 8)), np.zeros((2, N, 8))
            ),
            "non-numeric dtype <U1",
        ),
        (
            lambda obs: EstimatorOutput(
                toward(obs[:, 9:16], GOAL) + 1j, np.zeros((N, 8)), np.zeros((2, N, 8))
            ),
            "complex dtype",
        ),
        (
            lambda obs: EstimatorOutput(
                toward(obs[:, 9:16], GOAL), np.zeros((N, 8), complex), np.zeros((2, N, 8))
            ),
            "sigma2 has complex",
        ),
        (lambda obs: "not an output", "estimator returned str"),
        (
            lambda obs: EstimatorOutput(np.zeros(8), np.zeros((N, 8)), np.zeros((2, N, 8))),
            "shape (8,)",
        ),
    ],
)
def test_malformed_estimator_outputs_go_to_the_backup(make: Any, why: str) -> None:
    actions, infos, _ = loop(shield(make), steps=3)
    assert all(s == "backup" for s in infos[0].source)
    assert why in str(infos[0].fault[0])
    assert all(inside(a) for a in actions)


def _backup_with(phase: Any, unrec: Any) -> Any:
    def make(state: TaskState, obs: np.ndarray, mask: np.ndarray) -> BackupOutput:
        return BackupOutput(toward(state.joint_pos, HOME), phase, unrec)

    return make


@pytest.mark.parametrize(
    ("make", "why"),
    [
        (_backup_with(["a"], [None] * N), "backup phase is length 1, expected a list of 3"),
        (_backup_with(None, [None] * N), "backup phase is NoneType"),
        (_backup_with(["a"] * N, None), "backup unrecoverable is NoneType"),
        (_backup_with(["a"] * N, [None]), "backup unrecoverable is length 1"),
        (lambda s, o, m: BackupOutput(np.zeros((N, 8)) + 1j, ["a"] * N, [None] * N), "complex"),
        (lambda s, o, m: 42, "backup returned int"),
    ],
)
def test_malformed_backup_outputs_hold(make: Any, why: str) -> None:
    actions, infos, _ = loop(shield(lambda obs: 1 / 0, make), steps=3)
    assert all(s == "hold" for s in infos[0].source)
    assert why in str(infos[0].fault[0]) and "safe stop" in str(infos[0].fault[0])
    assert all(inside(a) for a in actions)


def test_a_backup_nan_in_one_env_holds_that_env_only() -> None:
    def make(state: TaskState, obs: np.ndarray, mask: np.ndarray) -> BackupOutput:
        a = toward(state.joint_pos, HOME)
        a[2, 4] = np.nan
        return BackupOutput(a, ["a"] * N, [None] * N)

    _, infos, _ = loop(shield(lambda obs: 1 / 0, make), steps=2)
    assert infos[0].source == ["backup", "backup", "hold"]


@pytest.fixture
def release() -> Iterator[threading.Event]:
    event = threading.Event()
    yield event
    event.set()


def test_a_hung_backup_is_cut_off_by_its_watchdog(release: threading.Event) -> None:
    calls = []

    def hang(state: TaskState, obs: np.ndarray, mask: np.ndarray) -> BackupOutput:
        calls.append(1)
        if len(calls) >= 2:
            release.wait(10.0)
        return home_backup(state, obs, mask)

    sh = shield(lambda obs: 1 / 0, hang, backup_budget_s=0.05)
    t0 = time.perf_counter()
    actions, infos, _ = loop(sh, steps=4)
    assert time.perf_counter() - t0 < 2.0
    sh.close()
    assert infos[0].source == ["backup"] * N
    assert infos[1].source == ["hold"] * N
    assert "backup overran its step budget" in str(infos[1].fault[0])
    assert len(calls) == 2  # the hung backup is not called again
    assert all(inside(a) for a in actions)


def test_a_hung_estimator_is_cut_off_by_default(release: threading.Event) -> None:
    def hang(obs: np.ndarray) -> EstimatorOutput:
        release.wait(10.0)
        return good_output(toward(obs[:, 9:16], GOAL))

    sh = shield(hang, first_call_budget_s=0.05)  # the default budget: 5 periods, 100 ms
    _, infos, _ = loop(sh, steps=2)
    sh.close()
    assert "estimator overran its step budget" in str(infos[0].fault[0])
    assert "> 100.0 ms" in str(infos[0].fault[0])


@pytest.mark.parametrize("n_step", [1, 5])
def test_a_step_with_another_batch_size_holds_every_env(n_step: int) -> None:
    sh = shield()
    sh.reset(N)
    arm = Fp3Arm(n_step)
    state = arm.state()
    action, info = sh.step(fp3_obs(state), state)
    assert action.shape == (n_step, 8) and info.source == ["hold"] * n_step
    assert "call shield.reset(n_envs=" in str(info.fault[0])
    np.testing.assert_allclose(action[:, :7], state.joint_pos)
    assert info.command_valid.all()


def test_step_before_reset_with_many_envs_holds() -> None:
    sh = shield()  # reset(1) only, in the constructor
    state = fp3_state(np.full((4, 7), np.nan))
    action, info = sh.step(fp3_obs(state), state)
    assert action.shape == (4, 8) and np.all(np.isfinite(action))
    assert not info.command_valid.any()  # no reference: home, not for a robot


@pytest.mark.parametrize(
    "obs", [None, "obs", np.zeros((N, 29), complex), np.zeros((N, 29), object)]
)
def test_garbage_observations_never_raise(obs: Any) -> None:
    sh = shield()
    sh.reset(N)
    action, info = sh.step(obs, Fp3Arm(N).state())
    assert inside(action) and all(s in ("backup", "hold") for s in info.source)


def test_a_switcher_returning_garbage_hands_over() -> None:
    sh = shield()
    sh.switcher.update = lambda sigma2, theta: "nope"  # type: ignore[method-assign,assignment,return-value]
    _, infos, _ = loop(sh, steps=2)
    assert infos[0].source == ["backup"] * N
    assert "switcher returned str" in str(infos[0].fault[0])


def test_a_shield_bug_still_answers_with_a_hold(monkeypatch: pytest.MonkeyPatch) -> None:
    sh = shield()
    _, _, arm = loop(sh, steps=2)
    monkeypatch.setattr(sh, "_step_all", lambda obs, state: 1 / 0)
    state = arm.state()
    action, info = sh.step(fp3_obs(state), state)
    assert info.source == ["hold"] * N and "shield internal error" in str(info.fault[0])
    assert inside(action)


def _hybrid_cell(faults: list[str | None]) -> CellResult:
    n = len(faults)
    return CellResult(
        cell_id="c", config_hash="h", simulator="toy", task="toy", mode="hybrid", size=5,
        quantile=0.95, group=0, seeds=list(range(n)), n_episodes=n, success=[True] * n,
        violation_kind=[None] * n, switched=[f is not None for f in faults],
        switch_step=[0] * n, length=[3] * n, fault=faults,
    )  # fmt: skip
