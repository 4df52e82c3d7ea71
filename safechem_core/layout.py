"""The observation and action layout every simulator and estimator shares (spec/SPEC.md).

All positions are in the robot base frame (m); quaternions are (w, x, y, z).
"""

from __future__ import annotations

#: control rate of the method (paper: physics 100 Hz with action repeat 2 -> 50 Hz policy)
CONTROL_HZ = 50.0
CONTROL_DT_S = 1.0 / CONTROL_HZ

N_JOINTS = 7
OBS_DIM = 29
ACTION_DIM = 8  # 7 joint-position targets (rad) + gripper opening width (m)
GRIPPER_OPEN_M = 0.08  # Franka Hand: each finger 0..0.04 m, coupled
GRIPPER_ACTION = N_JOINTS  # the action's column holding the gripper width

#: observation blocks, in order; they concatenate to the 29-D observation
OBS_BLOCKS: tuple[tuple[str, int], ...] = (
    ("tcp_pose", 7),  # TCP position (3) + quaternion (w, x, y, z)
    ("gripper", 2),  # finger joint positions (m)
    ("joint_pos", 7),  # rad
    ("joint_vel", 7),  # rad/s
    ("object_pos", 3),  # m
    ("goal_pos", 3),  # m
)


def _slices() -> dict[str, slice]:
    out: dict[str, slice] = {}
    start = 0
    for name, width in OBS_BLOCKS:
        out[name] = slice(start, start + width)
        start += width
    assert start == OBS_DIM
    return out


OBS_SLICES: dict[str, slice] = _slices()
TCP_POS = slice(0, 3)
TCP_QUAT = slice(3, 7)
GRIPPER = OBS_SLICES["gripper"]
JOINT_POS = OBS_SLICES["joint_pos"]
JOINT_VEL = OBS_SLICES["joint_vel"]
OBJECT_POS = OBS_SLICES["object_pos"]
GOAL_POS = OBS_SLICES["goal_pos"]

#: action components the shield monitors by default (the paper's n = 7 arm joints)
MONITORED_COMPONENTS: tuple[int, ...] = tuple(range(N_JOINTS))
