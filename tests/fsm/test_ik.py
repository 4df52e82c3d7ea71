"""The CasADi IK: its symbolic FK equals the numpy kinematics, and its solutions reach."""

from __future__ import annotations

import numpy as np
import pytest

from safechem_core.robot import kinematics, load_description
from safechem_core.robot.rotations import matrix_from_quat

pytest.importorskip("casadi")

from safechem_fsm.ik import CasadiIK, casadi_fk, shared_ik


@pytest.fixture(scope="module")
def ik() -> CasadiIK:
    return CasadiIK()


def test_casadi_fk_equals_numpy_fk() -> None:
    d = load_description()
    rng = np.random.default_rng(0)
    qs = rng.uniform(d.joint_lower, d.joint_upper, size=(50, 7))
    fn = casadi_fk(d)
    ref = kinematics.tcp_transform(qs)
    for q, t_ref in zip(qs, ref):
        t = np.asarray(fn(q), dtype=float)
        np.testing.assert_allclose(t, t_ref, atol=1e-9, rtol=0)


def test_ik_reaches_fk_targets_inside_limits(ik: CasadiIK) -> None:
    d = load_description()
    rng = np.random.default_rng(1)
    lo, hi = np.asarray(d.joint_lower) + 0.3, np.asarray(d.joint_upper) - 0.3
    for q_true in rng.uniform(lo, hi, size=(8, 7)):
        pos, quat = kinematics.fk(q_true)
        sol = ik.solve(pos, quat)
        assert sol.success, (sol.pos_err, sol.rot_err)
        assert np.all(sol.q >= ik.lower - 1e-12) and np.all(sol.q <= ik.upper + 1e-12)
        p2, q2 = kinematics.fk(sol.q)  # independent check with the numpy FK
        assert np.linalg.norm(p2 - pos) < 2e-4
        r_err = matrix_from_quat(q2).T @ matrix_from_quat(quat)
        assert np.arccos(np.clip((np.trace(r_err) - 1) / 2, -1, 1)) < 2e-3


def test_warm_start_stays_close_and_cache_hits(ik: CasadiIK) -> None:
    q0 = np.array([0.1, 0.5, 0.0, -2.2, 0.0, 2.8, 0.8])
    pos, quat = kinematics.fk(q0)
    first = ik.solve(pos, quat, q0)
    assert first.success
    # the warm start is (nearly) the answer: only the limit preference moves it, in the null space
    np.testing.assert_allclose(first.q, q0, atol=0.02)
    near = ik.solve(pos + np.array([0.0, 0.0, 0.02]), quat, first.q)
    assert near.success and np.max(np.abs(near.q - first.q)) < 0.2
    again = ik.solve(pos + np.array([0.0, 0.0, 0.02]), quat, first.q)
    assert again.solve_s == 0.0 and np.array_equal(again.q, near.q)


def test_unreachable_target_is_reported(ik: CasadiIK) -> None:
    sol = ik.solve(np.array([2.0, 0.0, 0.5]), np.array([1.0, 0.0, 0.0, 0.0]))
    assert not sol.success and sol.pos_err > 0.5


def test_solver_is_built_once_per_process() -> None:
    assert shared_ik() is shared_ik()
