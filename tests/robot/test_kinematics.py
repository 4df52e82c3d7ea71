"""Kinematics against a plain DH loop written here from the table, finite differences, and IK."""

from __future__ import annotations

import numpy as np
import pytest

from safechem_core.robot import kinematics as kin
from safechem_core.robot import load_description
from safechem_core.robot.rotations import (
    axis_angle_from_matrix,
    matrix_from_quat,
    quat_angle,
)

DESC = load_description()
LOWER = np.array(DESC.joint_lower)
UPPER = np.array(DESC.joint_upper)


# --- an independent reference: one matrix per elementary motion, straight from the DH table
def _rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def _rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def _trans(x: float, y: float, z: float) -> np.ndarray:
    t = np.eye(4)
    t[:3, 3] = (x, y, z)
    return t


def reference_frames(q: np.ndarray) -> list[np.ndarray]:
    """Joint 1..7 frames, flange, TCP for one configuration (7,)."""
    # Franka's DH table (FR3 / FP3 datasheet), typed in again rather than read from the description
    a = [0, 0, 0, 0.0825, -0.0825, 0, 0.088]
    d = [0.333, 0, 0.316, 0, 0.384, 0, 0]
    alpha = [0, -np.pi / 2, np.pi / 2, np.pi / 2, -np.pi / 2, np.pi / 2, np.pi / 2]
    t = np.eye(4)
    frames = []
    for i in range(7):
        t = t @ _rot_x(alpha[i]) @ _trans(a[i], 0, 0) @ _rot_z(q[i]) @ _trans(0, 0, d[i])
        frames.append(t)
    flange = t @ _trans(0, 0, 0.107)
    tcp = flange @ _rot_z(-np.pi / 4) @ _trans(0, 0, 0.1034)
    return [*frames, flange, tcp]


@pytest.fixture(scope="module")
def configs() -> np.ndarray:
    return np.random.default_rng(7).uniform(LOWER, UPPER, size=(300, 7))


def test_fk_frames_match_the_dh_loop(configs: np.ndarray) -> None:
    frames = kin.fk_frames(configs)
    assert frames.shape == (300, kin.N_FRAMES, 4, 4)
    ref = np.stack([np.stack(reference_frames(q)) for q in configs])
    assert np.max(np.abs(frames - ref)) < 1e-12


def test_fk_and_flange_pose_match_the_dh_loop(configs: np.ndarray) -> None:
    pos, quat = kin.fk(configs)
    fpos, fquat = kin.flange_pose(configs)
    assert pos.shape == (300, 3) and quat.shape == (300, 4)
    for i, q in enumerate(configs):
        ref = reference_frames(q)
        assert np.max(np.abs(pos[i] - ref[8][:3, 3])) < 1e-12
        assert np.max(np.abs(matrix_from_quat(quat[i]) - ref[8][:3, :3])) < 1e-12
        assert np.max(np.abs(fpos[i] - ref[7][:3, 3])) < 1e-12
        assert np.max(np.abs(matrix_from_quat(fquat[i]) - ref[7][:3, :3])) < 1e-12
    assert np.all(quat[:, 0] >= 0)
    np.testing.assert_allclose(np.linalg.norm(quat, axis=-1), 1.0, atol=1e-14)


def test_fk_broadcasts_over_leading_dims(configs: np.ndarray) -> None:
    q = configs[:12].reshape(3, 4, 7)
    pos, quat = kin.fk(q)
    assert pos.shape == (3, 4, 3) and quat.shape == (3, 4, 4)
    pos1, _ = kin.fk(configs[5])
    np.testing.assert_array_equal(pos.reshape(12, 3)[5], pos1)
    assert kin.jacobian(q).shape == (3, 4, 6, 7)
    with pytest.raises(ValueError, match="expected"):
        kin.fk(np.zeros(6))


def test_home_pose_tcp() -> None:
    home = np.array(DESC.home)
    pos, quat = kin.fk(home)
    print(
        f"\nFP3 home {home.round(4).tolist()} -> TCP {pos.tolist()} quat {quat.round(6).tolist()}"
    )
    # by hand: upper arm vertical, forearm horizontal, hand pointing down
    x = 0.0825 + 0.384 + 0.088
    z = 0.333 + 0.316 + 0.0825 - 0.107 - 0.1034
    np.testing.assert_allclose(pos, [x, 0.0, z], atol=1e-12)
    tcp_z = matrix_from_quat(quat)[:, 2]
    np.testing.assert_allclose(tcp_z, [0, 0, -1], atol=1e-12)
    # franka_ros' "ready" pose: its published TCP position is ≈ (0.307, 0, 0.487) m
    ready = np.array([0, -np.pi / 4, 0, -3 * np.pi / 4, 0, np.pi / 2, np.pi / 4])
    pos_ready, _ = kin.fk(ready)
    print(f"ready {ready.round(4).tolist()} -> TCP {pos_ready.tolist()}")
    np.testing.assert_allclose(pos_ready, [0.307, 0.0, 0.487], atol=1e-3)


def test_jacobian_matches_finite_differences(configs: np.ndarray) -> None:
    h = 1e-6
    for q in configs[:50]:
        jac = kin.jacobian(q)
        num = np.empty((6, 7))
        for j in range(7):
            dq = np.zeros(7)
            dq[j] = h
            tp, tm = kin.tcp_transform(q + dq), kin.tcp_transform(q - dq)
            num[:3, j] = (tp[:3, 3] - tm[:3, 3]) / (2 * h)
            # angular velocity in the base frame: log(R+ R-ᵀ) / 2h
            num[3:, j] = axis_angle_from_matrix(tp[:3, :3] @ tm[:3, :3].T) / (2 * h)
        assert np.max(np.abs(jac - num)) < 1e-6


@pytest.mark.parametrize("with_orientation", [True, False])
def test_ik_round_trips_random_configurations(configs: np.ndarray, with_orientation: bool) -> None:
    pos, quat = kin.fk(configs)
    res = kin.ik(pos, quat if with_orientation else None)
    assert res.q.shape == (300, 7) and res.success.shape == (300,)
    assert res.success.all(), f"{(~res.success).sum()} of 300 failed"
    assert np.all(res.q >= LOWER) and np.all(res.q <= UPPER)
    pos2, quat2 = kin.fk(res.q)
    pos_err = np.linalg.norm(pos2 - pos, axis=-1)
    assert pos_err.max() < 1e-5
    np.testing.assert_allclose(res.pos_err, pos_err, atol=1e-12)
    if with_orientation:
        assert quat_angle(quat2, quat).max() < 1e-5
    print(
        f"\nIK ({'pose' if with_orientation else 'position'}): max pos err {pos_err.max():.2e} m, "
        f"mean iterations {res.iterations.mean():.1f}"
    )


def test_ik_reports_unreachable_targets() -> None:
    res = kin.ik(np.array([[2.0, 0.0, 0.5], [0.4, 0.1, 0.4]]), restarts=1)
    assert not res.success[0] and res.pos_err[0] > 0.5  # 2 m away: beyond the ~0.9 m reach
    assert res.success[1]
    assert np.all(res.q >= LOWER) and np.all(res.q <= UPPER)


def test_ik_is_deterministic(configs: np.ndarray) -> None:
    pos, quat = kin.fk(configs[:20])
    a = kin.ik(pos, quat, seed=3)
    b = kin.ik(pos, quat, seed=3)
    np.testing.assert_array_equal(a.q, b.q)
