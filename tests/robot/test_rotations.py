"""Rotation helpers against matrix algebra (w, x, y, z convention)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from safechem_core.robot import rotations as rot

finite = st.floats(-1.0, 1.0, allow_nan=False)
quats = arrays(np.float64, (4,), elements=finite).filter(lambda q: np.linalg.norm(q) > 0.1)


def _random_quats(n: int, seed: int = 0) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def test_matrix_quat_round_trip() -> None:
    q = rot.quat_canonical(_random_quats(1000))
    m = rot.matrix_from_quat(q)
    np.testing.assert_allclose(
        m @ np.swapaxes(m, -1, -2), np.broadcast_to(np.eye(3), m.shape), atol=1e-14
    )
    np.testing.assert_allclose(np.linalg.det(m), 1.0, atol=1e-14)
    np.testing.assert_allclose(rot.quat_from_matrix(m), q, atol=1e-14)


def test_quat_from_matrix_near_half_turns() -> None:
    # 180° rotations: the trace branch would divide by ~0 here
    for axis in np.eye(3):
        m = rot.matrix_from_axis_angle(axis * np.pi)
        np.testing.assert_allclose(rot.matrix_from_quat(rot.quat_from_matrix(m)), m, atol=1e-15)


@settings(max_examples=200, deadline=None)
@given(quats, quats)
def test_quat_mul_is_matrix_product(q1: np.ndarray, q2: np.ndarray) -> None:
    lhs = rot.matrix_from_quat(rot.quat_mul(q1, q2)) * 1.0
    rhs = rot.matrix_from_quat(q1) @ rot.matrix_from_quat(q2)
    np.testing.assert_allclose(lhs, rhs, atol=1e-12)


def test_quat_angle_and_axis_angle() -> None:
    axes = np.random.default_rng(1).normal(size=(200, 3))
    axes /= np.linalg.norm(axes, axis=-1, keepdims=True)
    angles = np.concatenate([np.geomspace(1e-9, 1e-3, 50), np.linspace(1e-3, np.pi, 150)])
    q = rot.quat_from_axis_angle(axes, angles)
    np.testing.assert_allclose(rot.quat_angle(q), angles, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(rot.quat_angle(q, q), 0.0, atol=1e-15)
    # the relative angle between two rotations equals the angle of R1ᵀ R2
    q2 = _random_quats(200, 5)
    m_rel = np.swapaxes(rot.matrix_from_quat(q2), -1, -2) @ rot.matrix_from_quat(q)
    ang_ref = np.arccos(np.clip((np.trace(m_rel, axis1=-2, axis2=-1) - 1) / 2, -1, 1))
    np.testing.assert_allclose(rot.quat_angle(q, q2), ang_ref, atol=1e-7)
    rotvec = rot.axis_angle_from_matrix(rot.matrix_from_quat(q))
    np.testing.assert_allclose(rotvec, axes * angles[:, None], atol=1e-12)
    np.testing.assert_allclose(
        rot.matrix_from_axis_angle(rotvec), rot.matrix_from_quat(q), atol=1e-12
    )


def test_tilt_angle_is_angle_of_body_z_to_world_z() -> None:
    q = _random_quats(500, 2)
    z_world = rot.matrix_from_quat(q)[..., :, 2]
    ref = np.arccos(np.clip(z_world[..., 2], -1, 1))
    np.testing.assert_allclose(rot.tilt_angle(q), ref, atol=1e-7)
    # spin about the body's own z does not tilt it; 1e-8 rad tilts resolve
    spin = rot.quat_from_axis_angle(np.array([0.0, 0, 1]), np.linspace(0, 6, 7))
    np.testing.assert_allclose(rot.tilt_angle(spin), 0.0, atol=1e-15)
    tiny = rot.quat_from_axis_angle(np.array([1.0, 0, 0]), 1e-8)
    np.testing.assert_allclose(rot.tilt_angle(tiny), 1e-8, rtol=1e-6)
    tipped = rot.quat_from_axis_angle(np.array([0.0, 1, 0]), np.pi / 4)
    np.testing.assert_allclose(rot.tilt_angle(tipped), np.pi / 4, atol=1e-15)


def test_rpy_round_trip_and_elementary_rotations() -> None:
    rpy = np.random.default_rng(3).uniform(
        [-np.pi, -np.pi / 2 + 1e-3, -np.pi], [np.pi, np.pi / 2 - 1e-3, np.pi], size=(500, 3)
    )
    m = rot.matrix_from_rpy(rpy)
    ref = (
        rot.rot_z(rpy[:, 2])
        @ (rot.matrix_from_axis_angle(np.c_[0 * rpy[:, 1], rpy[:, 1], 0 * rpy[:, 1]]))
        @ rot.rot_x(rpy[:, 0])
    )
    np.testing.assert_allclose(m, ref, atol=1e-12)
    np.testing.assert_allclose(rot.matrix_from_rpy(rot.rpy_from_matrix(m)), m, atol=1e-12)
    locked = rot.matrix_from_rpy(np.array([0.3, np.pi / 2, -0.2]))
    np.testing.assert_allclose(rot.matrix_from_rpy(rot.rpy_from_matrix(locked)), locked, atol=1e-12)
