"""The envelope on its own: limits, rules, hold and sensor checks (spec/ENVELOPE.md)."""

from __future__ import annotations

import numpy as np
import pytest

from safechem_core.envelope import Envelope, real_array, resolve_limits
from safechem_core.errors import ConfigError
from safechem_core.layout import CONTROL_DT_S
from safechem_core.schemas import EnvelopeConfig, ShieldConfig
from tests.core.envelope_helpers import FP3, HOME, LOWER, STEP, UPPER, VMAX, fp3_state


def envelope(n: int = 1, **cfg: object) -> Envelope:
    return Envelope(resolve_limits(EnvelopeConfig(**cfg)), n)  # type: ignore[arg-type]


def measured(env: Envelope, q: np.ndarray, width: float = 0.04):  # type: ignore[no-untyped-def]
    return env.measure(None, fp3_state(q, width=np.full(q.shape[0], width)), q.shape[0])


def cmd(q: np.ndarray, width: float = 0.04) -> np.ndarray:
    return np.c_[q, np.full(q.shape[0], width)]


def test_limits_are_the_descriptions_with_its_margin() -> None:
    lim = resolve_limits(EnvelopeConfig())
    np.testing.assert_allclose(lim.lower, np.asarray(FP3.joint_lower) + 0.03)
    np.testing.assert_allclose(lim.upper, np.asarray(FP3.joint_upper) - 0.03)
    np.testing.assert_allclose(lim.velocity, VMAX)
    assert lim.gripper_max == pytest.approx(0.08) and lim.dt == CONTROL_DT_S
    wider = resolve_limits(EnvelopeConfig(position_margin_rad=0.1))
    np.testing.assert_allclose(wider.lower, np.asarray(FP3.joint_lower) + 0.1)
    assert resolve_limits(EnvelopeConfig(), "toy").velocity is None


def test_config_errors_name_the_field() -> None:
    with pytest.raises(ConfigError, match=r"envelope.robot='/nope.toml'"):
        resolve_limits(EnvelopeConfig(robot="/nope.toml"))
    with pytest.raises(ValueError, match="position_margin_rad"):
        EnvelopeConfig(position_margin_rad=0.5)
    with pytest.raises(ValueError, match="extra"):
        EnvelopeConfig(speed=1.0)  # type: ignore[call-arg]
    assert ShieldConfig().step_budget_s == 5 * CONTROL_DT_S
    assert ShieldConfig().backup_budget_s == 50 * CONTROL_DT_S


@pytest.mark.parametrize(
    ("offset", "width", "expected"),
    [
        (np.r_[100.0, np.zeros(6)], 0.04, "position limit: joint 1 target 100"),
        (np.zeros(7), 5.0, "gripper limit: width 5 m"),
        (np.r_[0.0, 0.0, 0.0, 0.0, 1.5 * STEP[4], 0.0, 0.0], 0.04, "velocity limit: joint 5"),
    ],
)
def test_check_names_the_violated_limit(offset: np.ndarray, width: float, expected: str) -> None:
    env = envelope()
    q = HOME[None].copy()
    meas = measured(env, q)
    assert env.check(cmd(q), meas, np.ones(1, bool)) == [None]
    (why,) = env.check(cmd(q + offset, width), meas, np.ones(1, bool))
    assert why is not None and expected in why


def test_reach_and_acceleration_rules() -> None:
    env = envelope()
    q = HOME[None].copy()
    meas = measured(env, q)
    a = cmd(q)
    # the previous command led the arm; one more step keeps the velocity rule but not the reach
    lead = env.limits.lead_s  # dt + tracking_lag_s
    env.commit(cmd(q + lead * VMAX - 0.5 * STEP), np.ones(1, bool), np.zeros(1, bool))
    (why,) = env.check(cmd(q + lead * VMAX + 0.4 * STEP), meas, np.ones(1, bool))
    assert why is not None and why.startswith("reach limit: joint 1")
    env = envelope()
    meas = measured(env, q)
    env.commit(a, np.ones(1, bool), np.zeros(1, bool))
    env.commit(cmd(q + 0.5 * STEP), np.ones(1, bool), np.zeros(1, bool))
    # full speed reversal: velocity +0.5 -> -0.5 of the limit in one period
    (why,) = env.check(cmd(q), measured(env, q + 0.5 * STEP), np.ones(1, bool))
    assert why is not None and why.startswith("acceleration limit")


def test_clamp_keeps_position_and_velocity_whatever_it_gets() -> None:
    env = envelope(2)
    q = np.stack([HOME, HOME])
    meas = measured(env, q)
    wild = cmd(q + np.array([[100.0] * 7, [-100.0] * 7]), 5.0)
    out, notes = env.clamp(wild, meas, np.ones(2, bool))
    assert np.all(out[:, :7] >= LOWER) and np.all(out[:, :7] <= UPPER)
    assert np.all(np.abs(out[:, :7] - q) <= STEP + 1e-12) and np.all(out[:, 7] == 0.08)
    assert all(n is not None and "limit:" in n for n in notes)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf, 1e308])
def test_the_hold_is_never_made_from_a_bad_reading(bad: float) -> None:
    env = envelope()
    q = HOME[None].copy()
    env.measure(None, fp3_state(q), 1)
    env.commit(cmd(q + 0.01), np.ones(1, bool), np.zeros(1, bool))
    broken = q.copy()
    broken[0, 3] = bad
    meas = measured(env, broken)
    assert not meas.ok[0] and meas.reason[0]
    action, valid = env.hold(meas, np.ones(1, bool))
    assert valid[0] and np.all(np.isfinite(action))
    np.testing.assert_allclose(action, cmd(q + 0.01))  # the last command that passed


def test_a_hold_with_no_reference_is_home_and_not_valid() -> None:
    env = envelope()
    meas = measured(env, np.full((1, 7), np.nan))
    action, valid = env.hold(meas, np.ones(1, bool))
    assert not valid[0] and np.all(np.isfinite(action))
    np.testing.assert_allclose(action[0, :7], HOME)


def test_the_hold_moves_to_the_measured_joints_within_the_velocity_bound() -> None:
    env = envelope()
    q = HOME[None].copy()
    env.measure(None, fp3_state(q), 1)
    env.commit(cmd(q + 0.2), np.ones(1, bool), np.zeros(1, bool))
    meas = measured(env, q + 0.01)
    action, _ = env.hold(meas, np.ones(1, bool))
    np.testing.assert_allclose(action[0, :7], np.maximum(q[0] + 0.01, q[0] + 0.2 - STEP))
    env.commit(action, np.ones(1, bool), np.ones(1, bool))
    again, _ = env.hold(measured(env, q + 0.02), np.ones(1, bool))  # the target stays fixed
    np.testing.assert_allclose(again[0, :7], np.maximum(q[0] + 0.01, action[0, :7] - STEP))


@pytest.mark.parametrize(
    ("reading", "why"),
    [
        (np.r_[np.nan, np.zeros(6)], "NaN or inf"),
        (np.r_[0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0], "outside the robot's limits"),
        (np.r_[0.3, np.zeros(6)], "jumped faster"),
    ],
)
def test_sensor_plausibility(reading: np.ndarray, why: str) -> None:
    env = envelope()
    assert env.measure(None, fp3_state(HOME[None]), 1).ok[0]
    q = HOME[None] + reading if why != "outside the robot's limits" else reading[None]
    meas = env.measure(None, fp3_state(q), 1)
    assert not meas.ok[0] and why in str(meas.reason[0])


def test_a_nan_joint_velocity_makes_the_reading_implausible() -> None:
    env = envelope()
    qd = np.zeros((1, 7))
    qd[0, 2] = np.nan
    assert not env.measure(None, fp3_state(HOME[None], qd), 1).ok[0]


@pytest.mark.parametrize(
    ("value", "why"),
    [
        (np.zeros((2, 8), complex), "complex dtype"),
        (np.zeros((2, 8), object), "non-numeric dtype object"),
        (np.full((2, 8), "x"), "non-numeric dtype <U1"),
        (np.zeros((2, 7)), "shape (2, 7)"),
        ([[0.0] * 8] * 2, "is a list"),
    ],
)
def test_real_array_refuses_what_is_not_real(value: object, why: str) -> None:
    _, problem = real_array(value, "x", (2, 8))
    assert why in problem
