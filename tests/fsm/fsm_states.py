"""Shared builders for the FSM tests: synthetic privileged states of the real tasks."""

from __future__ import annotations

import numpy as np

from safechem_core.interfaces import TaskState
from safechem_core.robot import kinematics, load_description
from safechem_core.tasks import EpisodeSampler, layout_arrays, load_task


def quat_tilted(deg: float) -> np.ndarray:
    """(w, x, y, z) of a rotation of `deg` degrees about the world x axis."""
    h = np.radians(deg) / 2
    return np.array([np.cos(h), np.sin(h), 0.0, 0.0])


def synthetic_state(
    task: str,
    n: int = 1,
    *,
    seed: int = 0,
    object_pos: np.ndarray | None = None,
    object_quat: np.ndarray | None = None,
    grasped: bool = False,
    q: np.ndarray | None = None,
    linvel: np.ndarray | None = None,
    extras: dict[str, np.ndarray] | None = None,
) -> TaskState:
    """A `TaskState` of `n` envs of a real task: layout from the task spec, the arm at `q`
    (default home), the object where given (default: at rest on its start fixture)."""
    spec = load_task(task)
    episodes = EpisodeSampler(spec, n, seed).draw(seed=seed)
    eps = [episodes[i] for i in range(n)]
    layout = layout_arrays(spec, eps)
    joints = np.tile(np.asarray(load_description().home), (n, 1)) if q is None else q
    tcp, tcp_quat = kinematics.fk(joints)
    obj = np.array([e.object_start_m for e in eps]) if object_pos is None else object_pos
    oq = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)) if object_quat is None else object_quat
    contacts = np.full((n, 2), grasped)
    return TaskState(
        joint_pos=joints,
        joint_vel=np.zeros((n, 7)),
        finger_pos=np.full((n, 2), 0.04 if not grasped else spec.object.radius_m),
        tcp_pos=tcp,
        tcp_quat=tcp_quat,
        object_pos=np.asarray(obj, dtype=float),
        object_quat=np.asarray(oq, dtype=float),
        object_linvel=np.zeros((n, 3)) if linvel is None else linvel,
        object_angvel=np.zeros((n, 3)),
        goal_pos=np.array([e.goal_m for e in eps]),
        grasped=np.full(n, grasped),
        finger_contacts=contacts,
        wrist_force=np.zeros((n, 3)),
        wrist_torque=np.zeros((n, 3)),
        step=np.zeros(n, dtype=np.int64),
        task=task,
        extras=dict(extras or {}),
        layout=layout,
    )
