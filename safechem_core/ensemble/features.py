"""The estimator's observation features: a declared, versioned transform of the 29-D layout.

The 29-D observation (`safechem_core.layout`) stays the contract between simulators and
estimators; what a member network reads is ``features(obs)``, named by
`BcRnnTrainConfig.features` and stored with the checkpoint's config, so training
(`safechem_core.ensemble.train`) and run time (`safechem_core.ensemble.estimator`) apply the
same function. numpy only.

``"raw"``: the observation as it is (any width: datasets read with other ``obs_keys`` too).

``"rel_rot6d_v1"`` (37 floats, from a 29-D observation):

========  =====  ===========================================================================
columns   width  what
========  =====  ===========================================================================
0:3       3      TCP position (m)
3:9       6      TCP orientation: the first two columns of its rotation matrix (continuous
                 in the rotation and the same for q and -q, unlike the quaternion, whose
                 w >= 0 canonicalisation flips its sign where w crosses 0)
9:11      2      finger positions (m)
11:18     7      joint positions (rad)
18:25     7      joint velocities (rad/s)
25:28     3      object position (m)
28:31     3      goal position (m)
31:34     3      object - TCP (m): where the grasp is, wherever the object stands
34:37     3      goal - object (m): how far the object still has to go
========  =====  ===========================================================================

``"rel_rot6d_novel_v1"`` (30 floats): the same without the joint velocities (columns 18:25
above), so the members cannot copy the servo's lag from the velocity (the "copycat" shortcut:
``target - q ~ g * qdot`` holds in the demos, and a policy that follows it feeds the velocity
back into its own command).

``"rel_rot6d_fine_v1"`` (43 floats): ``rel_rot6d_v1`` and, at 37:43, the two relative
vectors once more at millimetre scale, ``tanh(v / FINE_SCALE_M)`` (object - TCP, then goal -
object). The members read their inputs z-scored over the whole dataset, where a relative
vector spans tens of centimetres, so the few millimetres that decide whether a vial enters a
rack's hole (1.5 mm of clearance) are 0.01-0.04 of a standard deviation there (goal - object
in x and y, measured on 900 insertion demos); in the saturating copy 2 mm near the goal are
0.3-0.4 of one, and far from it the copy sits at +-1.

``"rel_rot6d_fine_novel_v1"`` (36 floats): ``rel_rot6d_fine_v1`` without the joint
velocities: ``rel_rot6d_novel_v1`` and, at 30:36, the two fine copies. The engines read a
joint's velocity at the end of a control step differently under the same actions: PyBullet's
servo sets the velocity at once on a new target, MuJoCo's PD servo moves it over the step
against the link's inertia, and on the FP3's joints 1-4 PyBullet reads 3-6 % less
(`scripts/velocity_readings.py`). A member that reads the velocity carries the difference
into its command; without it, the members infer the motion from the joint positions' history.

``"rel_rot6d_fine_fdvel_v1"`` (43 floats): ``rel_rot6d_fine_v1`` with the joint velocities
(columns 18:25) replaced by the control step's finite difference of the joint positions,
``(q_t - q_{t-1}) / 0.02 s`` (0 at an episode's first step). The engines agree on that
difference within 0.004-0.008 rad/s RMS where their velocity readings differ by 0.011-0.015
(`scripts/velocity_readings.py`), and the members still read their own speed: without any
velocity input their commands broke the joint-velocity limits in 69 % of MuJoCo lift episodes
(docs/results/cpu_recipe_novel/). The transform needs the previous step's joint positions
(`needs_previous_joints`): training takes them from the demo, the estimator keeps them per env.

A new transform gets a new name (``..._v2``); a name's meaning never changes, so a checkpoint
trained on it keeps working.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from ..errors import ConfigError
from ..layout import (
    CONTROL_DT_S,
    GOAL_POS,
    GRIPPER,
    JOINT_POS,
    JOINT_VEL,
    OBJECT_POS,
    OBS_DIM,
    TCP_POS,
    TCP_QUAT,
)

FeatureSet = Literal[
    "raw",
    "rel_rot6d_v1",
    "rel_rot6d_novel_v1",
    "rel_rot6d_fine_v1",
    "rel_rot6d_fine_novel_v1",
    "rel_rot6d_fine_fdvel_v1",
]
FEATURE_DIMS: dict[str, int] = {
    "rel_rot6d_v1": 37,
    "rel_rot6d_novel_v1": 30,
    "rel_rot6d_fine_v1": 43,
    "rel_rot6d_fine_novel_v1": 36,
    "rel_rot6d_fine_fdvel_v1": 43,
}
_NO_VELOCITY = ("rel_rot6d_novel_v1", "rel_rot6d_fine_novel_v1")
_FINE = ("rel_rot6d_fine_v1", "rel_rot6d_fine_novel_v1", "rel_rot6d_fine_fdvel_v1")
_FINITE_DIFFERENCE = ("rel_rot6d_fine_fdvel_v1",)
# The fine copies' scale (m): tanh is within 4 % of linear up to 3 mm off and saturates beyond
# about 3 cm, so the copy resolves the last centimetre of a placement.
FINE_SCALE_M = 0.01


def rotation_6d(quat: np.ndarray) -> np.ndarray:
    """`(..., 4)` quaternions (w, x, y, z), any norm -> `(..., 6)`: the rotation matrix's first
    column then its second (Zhou et al. 2019's continuous representation)."""
    q = np.asarray(quat, dtype=np.float64)
    q = q / np.maximum(np.linalg.norm(q, axis=-1, keepdims=True), 1e-12)
    w, x, y, z = (q[..., k] for k in range(4))
    col0 = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)], -1)
    col1 = np.stack([2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x)], -1)
    return np.concatenate([col0, col1], axis=-1)


def feature_dim(name: str, obs_dim: int) -> int:
    """The width of `name`'s features for observations `obs_dim` wide."""
    if name == "raw":
        return obs_dim
    _check(name, obs_dim)
    return FEATURE_DIMS[name]


def needs_previous_joints(name: str) -> bool:
    """Whether `features(name, ...)` reads the previous step's joint positions."""
    return name in _FINITE_DIFFERENCE


def previous_joints(obs: np.ndarray) -> np.ndarray:
    """`(T, 7)` for one episode's `(T, 29)` observations: the joint positions one step earlier
    (the first step's own at step 0, so its difference is 0, as at run time)."""
    q = np.asarray(obs, dtype=np.float64)[:, JOINT_POS]
    return np.concatenate([q[:1], q[:-1]], axis=0)


def features(name: str, obs: np.ndarray, prev_joints: np.ndarray | None = None) -> np.ndarray:
    """`obs` `(..., D)` -> `(..., feature_dim(name, D))` float64. `prev_joints` `(..., 7)`:
    each row's joint positions one control step earlier, for the transforms that read them
    (`needs_previous_joints`; ignored by the others)."""
    x = np.asarray(obs, dtype=np.float64)
    if name == "raw":
        return x
    _check(name, x.shape[-1])
    tcp, obj, goal = x[..., TCP_POS], x[..., OBJECT_POS], x[..., GOAL_POS]
    vel = [] if name in _NO_VELOCITY else [x[..., JOINT_VEL]]
    if name in _FINITE_DIFFERENCE:
        if prev_joints is None or np.shape(prev_joints) != x[..., JOINT_POS].shape:
            raise ValueError(
                f"features={name!r} needs the previous step's joint positions of every row, "
                f"shaped {x[..., JOINT_POS].shape}; got "
                f"{None if prev_joints is None else np.shape(prev_joints)}. Fix: pass "
                "prev_joints (`previous_joints(obs)` for one episode)."
            )
        vel = [(x[..., JOINT_POS] - np.asarray(prev_joints, np.float64)) / CONTROL_DT_S]
    parts = [tcp, rotation_6d(x[..., TCP_QUAT]), x[..., GRIPPER], x[..., JOINT_POS], *vel,
             obj, goal, obj - tcp, goal - obj]  # fmt: skip
    if name in _FINE:
        parts += [np.tanh((obj - tcp) / FINE_SCALE_M), np.tanh((goal - obj) / FINE_SCALE_M)]
    return np.concatenate(parts, axis=-1)


def velocity_columns(name: str, obs_dim: int) -> slice | None:
    """Where the joint velocities sit in `name`'s features (None: they are not there)."""
    if name == "raw":
        return JOINT_VEL if obs_dim == OBS_DIM else None
    _check(name, obs_dim)
    return None if name in _NO_VELOCITY else slice(18, 25)


def _check(name: str, obs_dim: int) -> None:
    if name not in FEATURE_DIMS:
        raise ConfigError(
            f"features={name!r} is not a known feature transform. Fix: use 'raw' or one of "
            f"{sorted(FEATURE_DIMS)}."
        )
    if obs_dim != OBS_DIM:
        raise ConfigError(
            f"features={name!r} reads the {OBS_DIM}-D layout observation but the observations "
            f"are {obs_dim} wide. Fix: read the dataset with the default obs_keys or use "
            "features='raw'."
        )
