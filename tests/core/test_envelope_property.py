"""The envelope's property: whatever the components return and the sensors read, every command
that leaves the Shield is finite, inside the position limits and the gripper range, and within
one period's velocity bound of the previous command (spec/ENVELOPE.md, "Guarantee")."""

from __future__ import annotations

from typing import Any

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from safechem_core.interfaces import BackupOutput, EstimatorOutput, TaskState
from safechem_core.schemas import Thresholds
from safechem_core.shield import Shield
from tests.core.envelope_helpers import (
    LOWER,
    STEP,
    UPPER,
    Fp3Arm,
    NeverSwitch,
    ScriptedBackup,
    ScriptedEstimator,
    fp3_obs,
    good_output,
    toward,
)

N = 2
ADVERSARIAL = [np.nan, np.inf, -np.inf, 1e308, -1e308, 100.0, -100.0, 5.0, 3.0, -3.0, 0.0]
OUTPUTS = ("good", "wild", "nan", "complex", "object", "shape", "raise", "none")
READINGS = ("good", "nan", "inf", "jump", "range", "huge")
floats = st.floats(allow_nan=True, allow_infinity=True, width=64)


def wild_array(data: st.DataObject, shape: tuple[int, ...]) -> np.ndarray:
    base = data.draw(st.sampled_from([*ADVERSARIAL, "random"]))
    if base == "random":
        flat = data.draw(
            st.lists(floats, min_size=int(np.prod(shape)), max_size=int(np.prod(shape)))
        )
        return np.asarray(flat, dtype=np.float64).reshape(shape)
    arr = np.full(shape, float(base))
    return arr


def estimator_output(data: st.DataObject, obs: np.ndarray) -> Any:
    kind = data.draw(st.sampled_from(OUTPUTS), label="estimator")
    good = toward(obs[:, 9:16], obs[:, 9:16] + 0.3)
    if kind == "good":
        return good_output(good)
    if kind == "raise":
        raise RuntimeError("injected")
    if kind == "none":
        return None
    if kind == "shape":
        return EstimatorOutput(good[:, :5], np.zeros((N, 8)), np.zeros((2, N, 8)))
    if kind == "complex":
        return EstimatorOutput(good + 1j, np.zeros((N, 8)), np.zeros((2, N, 8)))
    if kind == "object":
        return EstimatorOutput(good.astype(object), np.zeros((N, 8)), np.zeros((2, N, 8)))
    a = wild_array(data, (N, 8)) if kind == "wild" else np.where(np.eye(N, 8) > 0, np.nan, good)
    return EstimatorOutput(a, np.abs(wild_array(data, (N, 8))), np.zeros((2, N, 8)))


def backup_output(data: st.DataObject, state: TaskState) -> Any:
    kind = data.draw(st.sampled_from((*OUTPUTS, "short")), label="backup")
    q = np.nan_to_num(state.joint_pos)
    good = toward(q, q - 0.3)
    labels: list[str | None] = ["b"] * N
    if kind == "good":
        return BackupOutput(good, ["b"] * N, [None] * N)
    if kind == "raise":
        raise RuntimeError("injected")
    if kind in ("none", "short"):
        return BackupOutput(good, None if kind == "none" else ["b"], [None] * N)  # type: ignore[arg-type]
    if kind == "shape":
        return BackupOutput(good[:1], ["b"] * N, [None] * N)
    if kind == "complex":
        return BackupOutput(good + 1j, ["b"] * N, [None] * N)
    if kind == "object":
        return BackupOutput(good.astype(object), ["b"] * N, [None] * N)
    return BackupOutput(wild_array(data, (N, 8)), labels, [None] * N)  # type: ignore[arg-type]


def corrupt(data: st.DataObject, state: TaskState) -> TaskState:
    for i in range(N):
        kind = data.draw(st.sampled_from(READINGS), label=f"reading {i}")
        j = data.draw(st.integers(0, 6))
        if kind == "nan":
            state.joint_pos[i, j] = np.nan
        elif kind == "inf":
            state.joint_pos[i, j] = np.inf
        elif kind == "huge":
            state.joint_pos[i, j] = 1.8e308
        elif kind == "jump":
            state.joint_pos[i, j] += 0.5
        elif kind == "range":
            state.joint_pos[i, j] = 10.0
    return state


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data(), steps=st.integers(5, 25))
def test_every_command_is_finite_in_limits_and_rate_bounded(
    data: st.DataObject, steps: int
) -> None:
    thr = Thresholds(
        quantiles=[0.95],
        components=list(range(7)),
        theta=[[1e-4] * 7],
        bandwidths=[1e-5] * 7,
        n_samples=[9] * 7,
    )
    est = ScriptedEstimator(lambda obs: estimator_output(data, obs))
    backup = ScriptedBackup(lambda state, obs, mask: backup_output(data, state))
    shield = Shield(est, NeverSwitch(), backup, thr, step_budget_s=None, backup_budget_s=None)
    arm = Fp3Arm(N, seed=data.draw(st.integers(0, 99)))
    shield.reset(N)
    prev: np.ndarray | None = None
    prev_valid = np.zeros(N, bool)
    for t in range(steps):
        state = arm.state()
        if data.draw(st.booleans(), label=f"corrupt sensors at {t}"):
            state = corrupt(data, state)
        obs = fp3_obs(state)
        action, info = shield.step(obs, state)
        assert action.shape == (N, 8) and action.dtype == np.float64
        assert np.all(np.isfinite(action)), action
        assert np.all(action[:, :7] >= LOWER - 1e-12) and np.all(action[:, :7] <= UPPER + 1e-12)
        assert np.all((action[:, 7] >= 0.0) & (action[:, 7] <= 0.08))
        if prev is not None:
            both = prev_valid & info.command_valid
            step = np.abs(action[both, :7] - prev[both, :7])
            assert np.all(step <= STEP + 1e-9), (step / STEP, info.source, info.envelope)
        assert all(s in ("learned", "backup", "hold") for s in info.source)
        for i, s in enumerate(info.source):
            if s != "learned":
                assert info.fault[i] is not None  # every hand-over says why
        prev, prev_valid = action.copy(), info.command_valid.copy()
        arm.step(action)
    shield.close()
