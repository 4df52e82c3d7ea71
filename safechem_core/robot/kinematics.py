"""Forward kinematics, geometric Jacobian and damped-least-squares IK of the arm, in numpy.

All functions broadcast over leading dimensions: ``q`` is ``(..., 7)`` joint angles (rad) and
results are in the robot base frame (m). Quaternions are ``(w, x, y, z)``. Frames follow the
description's modified-DH chain (see `RobotDescription`); the TCP frame is the hand's
orientation (z out of the flange, y along the finger stroke) moved ``tcp_offset`` along z.

The module-level functions (`fk`, `jacobian`, `ik`, ...) use the FP3 description unless one is
passed; they share one cached `Kinematics` per description.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .description import RobotDescription, load_description
from .rotations import axis_angle_from_matrix, matrix_from_quat, quat_from_matrix

Array = NDArray[np.float64]

__all__ = [
    "FRAME_FLANGE",
    "FRAME_TCP",
    "N_FRAMES",
    "IkResult",
    "Kinematics",
    "fk",
    "fk_frames",
    "flange_pose",
    "ik",
    "jacobian",
    "kinematics_for",
    "tcp_transform",
]

N_JOINTS = 7
#: `fk_frames` index of the flange frame (indices 0..6 are the joint/link frames 1..7).
FRAME_FLANGE = 7
#: `fk_frames` index of the TCP frame.
FRAME_TCP = 8
N_FRAMES = 9
# IK stall test: an attempt whose squared error fell by less than this ratio over this many
# iterations is abandoned for a restart
_STALL_WINDOW = 15
_STALL_RATIO = 0.5


def _trans_rot(alpha: float, a: float, d: float) -> Array:
    """``RotX(alpha) · TransX(a) · TransZ(d)`` (the q-independent part of one DH row), (4, 4)."""
    ca, sa = np.cos(alpha), np.sin(alpha)
    return np.array(
        [
            [1.0, 0.0, 0.0, a],
            [0.0, ca, -sa, -sa * d],
            [0.0, sa, ca, ca * d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


@dataclass(frozen=True)
class IkResult:
    """Outcome of `ik`, shaped like the batch of targets.

    Attributes:
        q: joint angles (..., 7), rad, always inside the joint limits.
        success: (...,) True where both residuals are under the tolerances.
        pos_err: (...,) TCP position residual, m.
        rot_err: (...,) TCP orientation residual, rad (0 for position-only IK).
        iterations: (...,) iterations spent, summed over restarts.
    """

    q: Array
    success: NDArray[np.bool_]
    pos_err: Array
    rot_err: Array
    iterations: NDArray[np.int64]


class Kinematics:
    """Kinematics of one `RobotDescription` (constant DH transforms precomputed)."""

    def __init__(self, description: RobotDescription) -> None:
        self.description = description
        d = description
        # q-independent part of each joint transform; RotZ(q) and TransZ(d) commute, so
        # RotX·TransX·RotZ(q)·TransZ(d) = (RotX·TransX·TransZ(d))·RotZ(q)
        self._fixed = np.stack(
            [_trans_rot(d.dh_alpha[i], d.dh_a[i], d.dh_d[i]) for i in range(N_JOINTS)]
        )
        self._flange = _trans_rot(0.0, 0.0, d.flange_d)
        c, s = np.cos(d.hand_rot_z), np.sin(d.hand_rot_z)
        hand_tcp = np.eye(4)
        hand_tcp[:2, :2] = [[c, -s], [s, c]]
        hand_tcp[2, 3] = d.tcp_offset
        self._flange_to_tcp = hand_tcp
        self.lower = np.asarray(d.joint_lower)
        self.upper = np.asarray(d.joint_upper)
        self.home = np.asarray(d.home)

    # ----------------------------------------------------------------- forward kinematics
    def fk_frames(self, q: ArrayLike) -> Array:
        """Frames of joints 1..7, flange and TCP in the base frame, ``(..., 9, 4, 4)``.

        Index ``i < 7`` is link ``i + 1``'s frame (joint ``i + 1`` turns about its z);
        `FRAME_FLANGE` and `FRAME_TCP` name the last two.
        """
        q = np.asarray(q, dtype=np.float64)
        if q.shape[-1:] != (N_JOINTS,):
            raise ValueError(f"q has shape {q.shape}; expected (..., {N_JOINTS}) joint angles")
        out = np.empty((*q.shape[:-1], N_FRAMES, 4, 4))
        cq, sq = np.cos(q), np.sin(q)
        t = np.broadcast_to(np.eye(4), (*q.shape[:-1], 4, 4))
        for i in range(N_JOINTS):
            a = self._fixed[i]
            # a @ RotZ(q_i), written out: only the first two columns mix
            m = np.empty((*q.shape[:-1], 4, 4))
            c, s = cq[..., i, None], sq[..., i, None]
            m[..., :, 0] = a[:, 0] * c + a[:, 1] * s
            m[..., :, 1] = a[:, 1] * c - a[:, 0] * s
            m[..., :, 2] = a[:, 2]
            m[..., :, 3] = a[:, 3]
            t = t @ m
            out[..., i, :, :] = t
        out[..., FRAME_FLANGE, :, :] = t @ self._flange
        out[..., FRAME_TCP, :, :] = out[..., FRAME_FLANGE, :, :] @ self._flange_to_tcp
        return out

    def tcp_transform(self, q: ArrayLike) -> Array:
        """TCP pose as a homogeneous transform, ``(..., 4, 4)``."""
        return self.fk_frames(q)[..., FRAME_TCP, :, :]

    def fk(self, q: ArrayLike) -> tuple[Array, Array]:
        """TCP position ``(..., 3)`` (m) and orientation ``(..., 4)`` (w, x, y, z)."""
        t = self.tcp_transform(q)
        return t[..., :3, 3].copy(), quat_from_matrix(t[..., :3, :3])

    def flange_pose(self, q: ArrayLike) -> tuple[Array, Array]:
        """Flange position ``(..., 3)`` (m) and orientation ``(..., 4)`` (w, x, y, z)."""
        t = self.fk_frames(q)[..., FRAME_FLANGE, :, :]
        return t[..., :3, 3].copy(), quat_from_matrix(t[..., :3, :3])

    @staticmethod
    def _jacobian_from_frames(frames: Array) -> Array:
        z = frames[..., :N_JOINTS, :3, 2]  # joint axes (..., 7, 3)
        p = frames[..., :N_JOINTS, :3, 3]  # joint origins (..., 7, 3)
        p_tcp = frames[..., FRAME_TCP, None, :3, 3]
        lin = np.cross(z, p_tcp - p)
        return np.concatenate([np.swapaxes(lin, -1, -2), np.swapaxes(z, -1, -2)], axis=-2)

    def jacobian(self, q: ArrayLike) -> Array:
        """Geometric Jacobian at the TCP in the base frame, ``(..., 6, 7)``.

        Rows 0..2 map joint velocities (rad/s) to TCP linear velocity (m/s), rows 3..5 to the
        angular velocity (rad/s), both expressed in the base frame.
        """
        return self._jacobian_from_frames(self.fk_frames(q))

    # ----------------------------------------------------------------- inverse kinematics
    def _pose_error(
        self, q: Array, pos_t: Array, rot_t: Array | None
    ) -> tuple[Array, Array, Array, Array]:
        """Error vector (n, 3|6), its position / rotation norms (n,), Jacobian (n, 3|6, 7)."""
        frames = self.fk_frames(q)
        err = pos_t - frames[:, FRAME_TCP, :3, 3]
        jac = self._jacobian_from_frames(frames)
        e_pos = np.linalg.norm(err, axis=-1)
        if rot_t is None:
            return err, e_pos, np.zeros_like(e_pos), jac[:, :3]
        rot_vec = axis_angle_from_matrix(rot_t @ np.swapaxes(frames[:, FRAME_TCP, :3, :3], -1, -2))
        err = np.concatenate([err, rot_vec], axis=-1)
        return err, e_pos, np.linalg.norm(rot_vec, axis=-1), jac

    def _solve(
        self,
        q: Array,
        pos_t: Array,
        rot_t: Array | None,
        max_iters: int,
        tol_pos: float,
        tol_rot: float,
        damping: float,
        max_step: float,
        abandon_stalled: bool = True,
    ) -> tuple[Array, NDArray[np.bool_], Array, Array, NDArray[np.int64]]:
        """One IK attempt from ``q`` (n, 7): Levenberg-Marquardt-damped least squares.

        λ shrinks after a step that lowered the error and grows (the step is undone) after
        one that did not; joints pinned at a limit and pushed outwards drop out of the step
        (an active set), so clamping does not stall the other joints. With
        ``abandon_stalled``, a sample whose error stops falling is given up early (a restart
        from elsewhere is cheaper than crawling out of a local minimum).
        """
        q = q.copy()
        n = q.shape[0]
        err, e_pos, e_rot, jac = self._pose_error(q, pos_t, rot_t)
        cost = np.einsum("ij,ij->i", err, err)
        lam = np.full(n, damping)
        iters = np.zeros(n, dtype=np.int64)
        done = (e_pos < tol_pos) & (e_rot < tol_rot)
        active = np.flatnonzero(~done)
        eye = np.eye(err.shape[1])
        checkpoint = cost.copy()
        for it in range(max_iters):
            if active.size == 0:
                break
            j, e, qa = jac[active], err[active], q[active]
            dq = self._dls_step(j, e, lam[active], eye)
            pinned = ((qa <= self.lower + 1e-12) & (dq < 0)) | (
                (qa >= self.upper - 1e-12) & (dq > 0)
            )
            if pinned.any():
                dq = self._dls_step(j * ~pinned[:, None, :], e, lam[active], eye)
            biggest = np.max(np.abs(dq), axis=-1, keepdims=True)
            dq *= np.minimum(1.0, max_step / np.maximum(biggest, 1e-300))
            q_new = np.clip(qa + dq, self.lower, self.upper)
            err_n, e_pos_n, e_rot_n, jac_n = self._pose_error(q_new, pos_t[active], (
                None if rot_t is None else rot_t[active]))  # fmt: skip
            cost_n = np.einsum("ij,ij->i", err_n, err_n)
            better = cost_n < cost[active]
            acc = active[better]
            q[acc], err[acc], jac[acc], cost[acc] = (
                q_new[better],
                err_n[better],
                jac_n[better],
                cost_n[better],
            )
            e_pos[acc], e_rot[acc] = e_pos_n[better], e_rot_n[better]
            lam[active] = np.where(better, np.maximum(lam[active] * 0.3, 1e-6), lam[active] * 4.0)
            iters[active] += 1
            done[acc] = (e_pos[acc] < tol_pos) & (e_rot[acc] < tol_rot)
            # give up where the damping exploded or the error stopped falling (a local
            # minimum against the limits): a restart from elsewhere is cheaper
            alive = ~done[active] & (lam[active] < 1e6)
            if abandon_stalled and (it + 1) % _STALL_WINDOW == 0:
                alive &= cost[active] < _STALL_RATIO * checkpoint[active]
                checkpoint[active] = cost[active]
            active = active[alive]
        return q, done, e_pos, e_rot, iters

    @staticmethod
    def _dls_step(jac: Array, err: Array, lam: Array, eye: Array) -> Array:
        """``Jᵀ (J Jᵀ + λ² I)⁻¹ e`` per sample: (n, m, 7), (n, m), (n,) -> (n, 7)."""
        jt = np.swapaxes(jac, -1, -2)
        lhs = jac @ jt + (lam**2)[:, None, None] * eye
        return (jt @ np.linalg.solve(lhs, err[..., None]))[..., 0]

    def ik(
        self,
        target_pos: ArrayLike,
        target_quat: ArrayLike | None = None,
        q0: ArrayLike | None = None,
        *,
        max_iters: int = 200,
        tol_pos: float = 1e-7,
        tol_rot: float = 1e-7,
        damping: float = 1e-2,
        max_step: float = 0.3,
        restarts: int = 30,
        seed: int = 0,
    ) -> IkResult:
        """Damped-least-squares IK with joint-limit clamping, batched over targets.

        Each iteration solves ``dq = Jᵀ (J Jᵀ + λ² I)⁻¹ e`` for the pose error ``e``
        (position, and the rotation vector of ``R_target · Rᵀ`` when ``target_quat`` is
        given), scales ``dq`` to at most ``max_step`` rad, and clamps ``q`` to the limits.
        Targets not solved after ``max_iters`` (or whose error stopped halving every 15
        iterations, while restarts remain) restart from seeded random in-limit angles; the
        last attempt always runs to ``max_iters``.

        Args:
            target_pos: TCP positions (..., 3), m, base frame.
            target_quat: TCP orientations (..., 4) (w, x, y, z), or None for position only.
            q0: initial angles (..., 7) or (7,), rad; default the home pose.
            max_iters: iterations per attempt.
            tol_pos: position tolerance, m.
            tol_rot: orientation tolerance, rad.
            damping: λ of the damped least squares (m / rad); keeps steps finite near
                singularities.
            max_step: largest joint step per iteration (rad, infinity norm).
            restarts: attempts after the first, from random angles.
            seed: seed of the restart angles (deterministic results).

        Returns:
            IkResult shaped like the batch.
        """
        pos_t = np.asarray(target_pos, dtype=np.float64)
        batch = pos_t.shape[:-1]
        pos_t = pos_t.reshape(-1, 3)
        n = pos_t.shape[0]
        rot_t = None
        if target_quat is not None:
            rot_t = matrix_from_quat(np.broadcast_to(target_quat, (*batch, 4))).reshape(-1, 3, 3)
        q = np.broadcast_to(self.home if q0 is None else np.asarray(q0, float), (*batch, 7))
        q = np.clip(q.reshape(-1, 7), self.lower, self.upper)

        rng = np.random.default_rng(seed)
        iterations = np.zeros(n, dtype=np.int64)
        pos_err = np.full(n, np.inf)
        rot_err = np.zeros(n)
        done = np.zeros(n, dtype=bool)
        for attempt in range(restarts + 1):
            todo = np.flatnonzero(~done)
            if todo.size == 0:
                break
            if attempt > 0:
                q[todo] = rng.uniform(self.lower, self.upper, size=(todo.size, 7))
            q[todo], ok, pe, re, its = self._solve(
                q[todo], pos_t[todo], None if rot_t is None else rot_t[todo],
                max_iters, tol_pos, tol_rot, damping, max_step,
                abandon_stalled=attempt < restarts,  # the last attempt runs to max_iters
            )  # fmt: skip
            done[todo], pos_err[todo], rot_err[todo] = ok, pe, re
            iterations[todo] += its
        return IkResult(
            q=q.reshape((*batch, 7)),
            success=done.reshape(batch),
            pos_err=pos_err.reshape(batch),
            rot_err=rot_err.reshape(batch),
            iterations=iterations.reshape(batch),
        )


@functools.lru_cache(maxsize=8)
def kinematics_for(description: RobotDescription | None = None) -> Kinematics:
    """The cached `Kinematics` of a description (None: the FP3 default)."""
    return Kinematics(description if description is not None else load_description())


def fk_frames(q: ArrayLike, description: RobotDescription | None = None) -> Array:
    """Joint 1..7, flange and TCP frames ``(..., 9, 4, 4)``; see `Kinematics.fk_frames`."""
    return kinematics_for(description).fk_frames(q)


def tcp_transform(q: ArrayLike, description: RobotDescription | None = None) -> Array:
    """TCP homogeneous transform ``(..., 4, 4)``; see `Kinematics.tcp_transform`."""
    return kinematics_for(description).tcp_transform(q)


def fk(q: ArrayLike, description: RobotDescription | None = None) -> tuple[Array, Array]:
    """TCP position ``(..., 3)`` (m) and quaternion ``(..., 4)``; see `Kinematics.fk`."""
    return kinematics_for(description).fk(q)


def flange_pose(q: ArrayLike, description: RobotDescription | None = None) -> tuple[Array, Array]:
    """Flange position ``(..., 3)`` and quaternion ``(..., 4)``; see `Kinematics.flange_pose`."""
    return kinematics_for(description).flange_pose(q)


def jacobian(q: ArrayLike, description: RobotDescription | None = None) -> Array:
    """Geometric TCP Jacobian ``(..., 6, 7)``, linear rows first; see `Kinematics.jacobian`."""
    return kinematics_for(description).jacobian(q)


def ik(
    target_pos: ArrayLike,
    target_quat: ArrayLike | None = None,
    q0: ArrayLike | None = None,
    *,
    description: RobotDescription | None = None,
    **options: Any,
) -> IkResult:
    """Damped-least-squares IK; see `Kinematics.ik` for the options."""
    return kinematics_for(description).ik(target_pos, target_quat, q0, **options)
