"""CasADi / IPOPT inverse kinematics of the arm, built symbolically from the robot description.

The forward kinematics is assembled from the same `RobotDescription` the numpy kinematics and
the simulators read (modified DH rows, flange, hand rotation, TCP offset), so nothing is
re-typed. The NLP, per target pose::

    min_q  (|p(q) - p*|² + ρ² · (3 - tr(R*ᵀ R(q)))) / ε²          pose error (≈ |e_p|² + ρ²θ²)
           + λ_seed · |q - q_seed|²                             stay near the warm start
           + λ_limit · Σ_i ((q_i - mid_i) / half_i)⁴            keep away from the limits
    s.t.   lower + margin <= q <= upper - margin

One `casadi.nlpsol` is built per process (per description and weights) and reused; solves are
warm-started from `q_seed` and cached by (target, seed) so a waypoint is solved once.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from safechem_core.errors import require
from safechem_core.robot import RobotDescription, load_description
from safechem_core.robot.rotations import matrix_from_quat, quat_angle, quat_from_matrix

#: pose error scale ε (m): an error of ε costs 1
_EPS_M = 2e-2
#: weight ρ converting rotation error to an equivalent distance (m / rad)
_RHO_M = 0.3


@dataclass(frozen=True)
class IkSolution:
    """One IK solve.

    Attributes:
        q: `(7,)` joint angles (rad), inside the limits (minus the margin).
        success: position and orientation residuals under the tolerances.
        pos_err: TCP position residual (m). rot_err: orientation residual (rad).
        solve_s: wall time of the solve (s); 0 for a cache hit.
    """

    q: np.ndarray
    success: bool
    pos_err: float
    rot_err: float
    solve_s: float


def casadi_fk(description: RobotDescription | None = None) -> Any:
    """A `casadi.Function` ``q (7) -> T_tcp (4x4)`` built from the description's DH chain."""
    ca = require("casadi", "fsm")
    d = description if description is not None else load_description()
    q = ca.SX.sym("q", 7)

    def rot_x_trans(alpha: float, a: float, dz: float) -> Any:
        c, s = np.cos(alpha), np.sin(alpha)
        return ca.SX(
            np.array([[1, 0, 0, a], [0, c, -s, -s * dz], [0, s, c, c * dz], [0, 0, 0, 1.0]])
        )

    def rot_z(angle: Any) -> Any:
        c, s = ca.cos(angle), ca.sin(angle)
        m = ca.SX.eye(4)
        m[0, 0], m[0, 1], m[1, 0], m[1, 1] = c, -s, s, c
        return m

    t = ca.SX.eye(4)
    for i in range(7):
        # RotX(alpha)·TransX(a)·RotZ(q)·TransZ(d) == (RotX·TransX·TransZ(d))·RotZ(q)
        t = t @ rot_x_trans(d.dh_alpha[i], d.dh_a[i], d.dh_d[i]) @ rot_z(q[i])
    t = t @ rot_x_trans(0.0, 0.0, d.flange_d) @ rot_z(d.hand_rot_z)
    t = t @ rot_x_trans(0.0, 0.0, d.tcp_offset)
    return ca.Function("fk_tcp", [q], [t], ["q"], ["T"])


class CasadiIK:
    """Pose IK with IPOPT; one solver per instance, warm-started and cached.

    Args:
        description: the robot (default FP3).
        limit_margin_rad: keep this far inside every joint limit (rad).
        seed_weight: λ_seed, pull towards the warm start (1/rad²).
        limit_weight: λ_limit, the quartic push away from the limits.
        tol_pos_m / tol_rot_rad: residuals under which a solve counts as a success.
        max_iter: IPOPT iterations per solve.
        cache_size: solved (target, seed) pairs kept.
        restarts: starting postures tried when the warm start ends in a poor local minimum.
    """

    def __init__(
        self,
        description: RobotDescription | None = None,
        *,
        limit_margin_rad: float = 0.03,
        seed_weight: float = 1e-3,
        limit_weight: float = 2e-3,
        tol_pos_m: float = 2e-4,
        tol_rot_rad: float = 2e-3,
        max_iter: int = 150,
        cache_size: int = 4096,
        restarts: int = 8,
    ) -> None:
        ca = require("casadi", "fsm")
        self.description = description if description is not None else load_description()
        d = self.description
        self.lower = np.asarray(d.joint_lower) + limit_margin_rad
        self.upper = np.asarray(d.joint_upper) - limit_margin_rad
        self.home = np.clip(np.asarray(d.home), self.lower, self.upper)
        self.tol_pos_m, self.tol_rot_rad = tol_pos_m, tol_rot_rad
        self.fk_fn = casadi_fk(d)
        q = ca.SX.sym("q", 7)
        p = ca.SX.sym("p", 3 + 9 + 7)  # target position, target rotation (column-major), seed
        t = self.fk_fn(q)
        pos_t, rot_t, seed = p[:3], ca.reshape(p[3:12], 3, 3), p[12:19]
        e_pos = t[:3, 3] - pos_t
        rot_cost = 3.0 - ca.trace(rot_t.T @ t[:3, :3])
        mid = (np.asarray(d.joint_lower) + np.asarray(d.joint_upper)) / 2
        half = (np.asarray(d.joint_upper) - np.asarray(d.joint_lower)) / 2
        cost = (ca.sumsqr(e_pos) + _RHO_M**2 * rot_cost) / _EPS_M**2
        cost += seed_weight * ca.sumsqr(q - seed)
        cost += limit_weight * ca.sum1(((q - mid) / half) ** 4)
        opts = {
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "print_time": 0,
            "ipopt.max_iter": max_iter,
            "ipopt.tol": 1e-6,
            "ipopt.acceptable_tol": 1e-4,
            "ipopt.mu_strategy": "adaptive",
            "ipopt.bound_push": 1e-6,
            "ipopt.bound_frac": 1e-6,
        }
        self._solver = ca.nlpsol("fsm_ik", "ipopt", {"x": q, "p": p, "f": cost}, opts)
        rng = np.random.default_rng(7)
        self._restarts = [self.home] + [
            rng.uniform(self.lower, self.upper) for _ in range(max(0, restarts - 1))
        ]
        self._cache: dict[tuple[float, ...], IkSolution] = {}
        self._cache_size = cache_size
        self.n_solves = 0
        self.solve_time_s = 0.0

    def fk(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """TCP position `(3,)` (m) and quaternion `(4,)` (w, x, y, z) from the CasADi FK."""
        t = np.asarray(self.fk_fn(np.asarray(q, dtype=float)), dtype=float)
        return t[:3, 3], np.asarray(quat_from_matrix(t[:3, :3]))

    def solve(
        self,
        pos: np.ndarray,
        quat: np.ndarray,
        seed: np.ndarray | None = None,
        *,
        restart: bool = True,
    ) -> IkSolution:
        """IK of one TCP pose, warm-started from `seed` `(7,)` (default: home).

        If the warm start ends in a poor local minimum, the home pose and fixed pseudo-random
        postures are tried (the regulariser still pulls towards `seed`); the best is kept.
        ``restart=False`` skips that, for targets that must stay in the seed's posture.
        """
        pos = np.asarray(pos, dtype=float)
        quat = np.asarray(quat, dtype=float)
        q0 = self.home if seed is None else np.clip(np.asarray(seed, float), self.lower, self.upper)
        key = tuple(float(v) for v in np.round(np.concatenate([pos, quat, q0]), 7).ravel())
        key += (float(restart),)
        hit = self._cache.get(key)
        if hit is not None:
            return IkSolution(hit.q.copy(), hit.success, hit.pos_err, hit.rot_err, 0.0)
        start = time.perf_counter()
        best = self._solve_from(pos, quat, q0, q0)
        # a poor local minimum: restart from home, then from fixed pseudo-random postures
        # (deterministic), still pulled towards the warm start
        for x0 in self._restarts if restart and not best.success else ():
            other = self._solve_from(pos, quat, x0, q0)
            if other.pos_err + _RHO_M * other.rot_err < best.pos_err + _RHO_M * best.rot_err:
                best = other
            if best.success:
                break
        elapsed = time.perf_counter() - start
        self.solve_time_s += elapsed
        sol = IkSolution(best.q, best.success, best.pos_err, best.rot_err, elapsed)
        if len(self._cache) >= self._cache_size:
            self._cache.pop(next(iter(self._cache)))
        self._cache[key] = sol
        return IkSolution(sol.q.copy(), sol.success, sol.pos_err, sol.rot_err, elapsed)

    def _solve_from(
        self, pos: np.ndarray, quat: np.ndarray, x0: np.ndarray, seed: np.ndarray
    ) -> IkSolution:
        rot = matrix_from_quat(quat)
        params = np.r_[pos, rot.reshape(-1, order="F"), seed]
        res = self._solver(x0=x0, p=params, lbx=self.lower, ubx=self.upper)
        self.n_solves += 1
        q = np.clip(np.asarray(res["x"], dtype=float).ravel(), self.lower, self.upper)
        p_q, quat_q = self.fk(q)
        pos_err = float(np.linalg.norm(p_q - pos))
        rot_err = float(quat_angle(quat_q, quat))
        ok = pos_err <= self.tol_pos_m and rot_err <= self.tol_rot_rad
        return IkSolution(q, ok, pos_err, rot_err, 0.0)

    def clear_cache(self) -> None:
        """Forget every cached solve (e.g. before timing cold solves)."""
        self._cache.clear()


@functools.lru_cache(maxsize=4)
def shared_ik(description: RobotDescription | None = None) -> CasadiIK:
    """The process-wide `CasadiIK` of a description (built once: nlpsol construction is slow)."""
    return CasadiIK(description)
