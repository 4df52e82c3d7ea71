"""Per-step success and safety-violation tests of a task, batched over envs (numpy only).

The simulator reports the object's pose and velocity and the finger contacts; this module
decides, the same way for every simulator, whether each env succeeded (the success condition
held for `SuccessSpec.hold_steps` consecutive control steps) and whether it violated safety
this step, and of which kind (``"drop"`` or ``"tilt"``, see `SafetySpec`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .spec import TaskSpec

VIOLATION_KINDS: tuple[str, ...] = ("drop", "tilt")


def axis_cos(quat: np.ndarray) -> np.ndarray:
    """`(n,)` cosine of the angle between a body's z axis and the world vertical.

    Args:
        quat: `(n, 4)` unit quaternions (w, x, y, z).
    """
    q = np.asarray(quat, dtype=float)
    return 1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2)


def lowest_point_z(
    pos: np.ndarray, cos_tilt: np.ndarray, radius: np.ndarray, height: np.ndarray
) -> np.ndarray:
    """`(n,)` height of the lowest point of an upright-frame cylinder (m).

    The lowest point of a cylinder whose axis is tilted by theta lies (h/2)|cos theta| +
    r sin theta below its centre.
    """
    c = np.clip(cos_tilt, -1.0, 1.0)
    s = np.sqrt(1.0 - c * c)
    return pos[:, 2] - 0.5 * height * np.abs(c) - radius * s


def _inside_box(xy: np.ndarray, center: np.ndarray, footprint: np.ndarray) -> np.ndarray:
    d = np.abs(xy - center[:, :2])
    return (d[:, 0] <= footprint[:, 0] / 2) & (d[:, 1] <= footprint[:, 1] / 2)


def support_top(spec: TaskSpec, xy: np.ndarray, layout: dict[str, np.ndarray]) -> np.ndarray:
    """`(n,)` height of the highest support surface under each object centre (m).

    The bench is 0; a fixture's top counts inside its footprint; inside a rack hole the hole's
    floor counts instead of the rack's top.
    """
    top = np.zeros(xy.shape[0])
    for prefix, fixture in (("start", spec.start_fixture), ("goal", spec.goal_fixture)):
        if fixture is None:
            continue
        center = layout["start_fixture_m" if prefix == "start" else "goal_fixture_m"]
        inside = _inside_box(xy, center, layout[f"{prefix}_footprint_m"])
        level = np.where(inside, layout[f"{prefix}_top_m"], 0.0)
        if fixture.kind == "rack":
            slot = layout["slot_m"]
            k = (fixture.n_slots or 1) // 2
            offsets = np.arange(-k, k + 1) * layout["slot_pitch_m"][:, None]  # (n, n_slots)
            dx = np.abs(xy[:, 0] - slot[:, 0])[:, None]
            dy = np.abs(xy[:, 1, None] - (slot[:, 1, None] + offsets))
            r = layout["slot_radius_m"][:, None]
            in_hole = np.any((dx <= r) & (dy <= r), axis=1)
            level = np.where(inside & in_hole, slot[:, 2], level)
        top = np.maximum(top, level)
    return top


@dataclass
class StepVerdict:
    """The tests' result for one control step; every array is `(n_envs,)`."""

    success: np.ndarray  # bool: the success condition has held for hold_steps steps
    violation: np.ndarray  # bool
    kind: list[str | None]
    extras: dict[str, np.ndarray]


class TaskMonitor:
    """Stateful success / safety tests for `n_envs` envs of one task.

    State per env: whether the object is held (grasped, and not yet set down on a support)
    and how many consecutive steps the success condition has held. `reset(mask)` clears it.
    """

    def __init__(self, spec: TaskSpec, n_envs: int) -> None:
        self.spec = spec
        self.n_envs = n_envs
        self.held = np.zeros(n_envs, dtype=bool)
        self.count = np.zeros(n_envs, dtype=np.int64)
        self._cos_upright = float(np.cos(np.radians(spec.success.upright_tol_deg)))
        self._cos_tilt = float(np.cos(np.radians(spec.safety.tilt_limit_deg)))

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Forget the history of all envs, or of those in `mask` (bool `(n_envs,)`)."""
        m = slice(None) if mask is None else np.asarray(mask, dtype=bool)
        self.held[m] = False
        self.count[m] = 0

    def update(
        self,
        object_pos: np.ndarray,
        object_quat: np.ndarray,
        object_linvel: np.ndarray,
        finger_contacts: np.ndarray,
        goal_pos: np.ndarray,
        layout: dict[str, np.ndarray],
        *,
        advance: bool = True,
    ) -> StepVerdict:
        """Evaluate one step.

        Args:
            object_pos: `(n, 3)` object centre (m). object_quat: `(n, 4)` (w, x, y, z).
            object_linvel: `(n, 3)` m/s. finger_contacts: `(n, 2)` bool (left, right pad
            touches the object). goal_pos: `(n, 3)`. layout: `TaskState.layout` arrays.
            advance: update the held / hold-count state (False: evaluate without stepping,
                e.g. right after a reset).
        """
        spec = self.spec
        cos_t = axis_cos(object_quat)
        grasped = finger_contacts[:, 0] & finger_contacts[:, 1]
        released = ~(finger_contacts[:, 0] | finger_contacts[:, 1])
        radius, height = layout["object_radius_m"], layout["object_height_m"]
        bottom = lowest_point_z(object_pos, cos_t, radius, height)
        top = support_top(spec, object_pos[:, :2], layout)
        above = bottom - top
        resting = above <= spec.safety.drop_height_m

        held = (self.held | grasped) & ~(released & resting)
        safety = spec.safety
        ext = layout["table_extent_m"]
        off_table = (
            (object_pos[:, 0] < ext[:, 0])
            | (object_pos[:, 0] > ext[:, 1])
            | (object_pos[:, 1] < ext[:, 2])
            | (object_pos[:, 1] > ext[:, 3])
            | (object_pos[:, 2] < layout["table_top_m"])
        )
        fell_from_grip = (
            held
            & ~grasped
            & (above > safety.drop_height_m)
            & (object_linvel[:, 2] < -safety.drop_speed_mps)
        )
        on_bench = bottom < layout["table_top_m"] + safety.bench_contact_m
        drop = fell_from_grip | on_bench | off_table
        tilt = cos_t < self._cos_tilt
        violation = drop | tilt
        kind: list[str | None] = [
            "drop" if d else ("tilt" if t else None) for d, t in zip(drop, tilt)
        ]

        goal_dist = np.linalg.norm(object_pos - goal_pos, axis=1)
        upright = cos_t >= self._cos_upright
        extras: dict[str, np.ndarray] = {}
        s = spec.success
        if s.kind == "held_at_goal":
            cond = grasped & (goal_dist <= s.goal_tol_m)
        elif s.kind == "placed_at_goal":
            cond = released & upright & (goal_dist <= s.goal_tol_m)
        else:  # seated
            slot = layout["slot_m"]
            xy_off = np.linalg.norm(object_pos[:, :2] - slot[:, :2], axis=1)
            seated = (xy_off <= s.seat_xy_tol_m) & (np.abs(bottom - slot[:, 2]) <= s.seat_z_tol_m)
            extras["seated"] = seated & upright
            cond = released & upright & seated
        count = np.where(cond, self.count + 1, 0) if advance else self.count.copy()
        if advance:
            self.held = held
            self.count = count
        extras.update(
            tilt_deg=np.degrees(np.arccos(np.clip(cos_t, -1.0, 1.0))),
            height_above_support_m=above,
            support_top_m=top,
            goal_dist_m=goal_dist,
            held=held if advance else self.held.copy(),
            released=released,
            success_count=count,
        )
        return StepVerdict(
            success=count >= s.hold_steps, violation=violation, kind=kind, extras=extras
        )
