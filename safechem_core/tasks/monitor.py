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
    x, y = q[:, 1], q[:, 2]
    return 1.0 - 2.0 * (x * x + y * y)


def lowest_point_z(
    pos: np.ndarray, cos_tilt: np.ndarray, radius: np.ndarray, height: np.ndarray
) -> np.ndarray:
    """`(n,)` height of the lowest point of an upright-frame cylinder (m).

    The lowest point of a cylinder whose axis is tilted by theta lies (h/2)|cos theta| +
    r sin theta below its centre.
    """
    c = np.minimum(np.maximum(cos_tilt, -1.0), 1.0)
    s = np.sqrt(1.0 - c * c)
    return pos[:, 2] - 0.5 * height * np.abs(c) - radius * s


@dataclass(frozen=True)
class _Surface:
    """A fixture's support surface for `support_top`, as `(n,)` arrays (m)."""

    cx: np.ndarray
    cy: np.ndarray
    hx: np.ndarray
    hy: np.ndarray
    top: np.ndarray
    holes_x: np.ndarray | None = None  # (n,) rack hole centre x
    holes_y: np.ndarray | None = None  # (n, n_slots) rack hole centres y
    hole_r: np.ndarray | None = None  # (n, 1) hole half width
    floor: np.ndarray | None = None  # (n,) hole floor height


def _surfaces(spec: TaskSpec, layout: dict[str, np.ndarray]) -> list[_Surface]:
    out = []
    for prefix, fixture in (("start", spec.start_fixture), ("goal", spec.goal_fixture)):
        if fixture is None:
            continue
        center = layout[f"{prefix}_fixture_m"]
        half = layout[f"{prefix}_footprint_m"] / 2
        kw: dict[str, np.ndarray] = {}
        if fixture.kind == "rack":
            slot = layout["slot_m"]
            k = (fixture.n_slots or 1) // 2
            offsets = np.arange(-k, k + 1) * layout["slot_pitch_m"][:, None]
            kw = dict(
                holes_x=slot[:, 0],
                holes_y=slot[:, 1, None] + offsets,
                hole_r=layout["slot_radius_m"][:, None],
                floor=slot[:, 2],
            )
        out.append(
            _Surface(
                center[:, 0], center[:, 1], half[:, 0], half[:, 1], layout[f"{prefix}_top_m"], **kw
            )
        )
    return out


def _support_top(surfaces: list[_Surface], xy: np.ndarray) -> np.ndarray:
    x, y = xy[:, 0], xy[:, 1]
    top = np.zeros(xy.shape[0])
    for f in surfaces:
        inside = (np.abs(x - f.cx) <= f.hx) & (np.abs(y - f.cy) <= f.hy)
        level = np.where(inside, f.top, 0.0)
        if f.holes_y is not None:
            assert f.holes_x is not None and f.hole_r is not None and f.floor is not None
            in_hole = (np.abs(x - f.holes_x)[:, None] <= f.hole_r) & (
                np.abs(y[:, None] - f.holes_y) <= f.hole_r
            )
            level = np.where(inside & in_hole.any(axis=1), f.floor, level)
        np.maximum(top, level, out=top)
    return top


def support_top(spec: TaskSpec, xy: np.ndarray, layout: dict[str, np.ndarray]) -> np.ndarray:
    """`(n,)` height of the highest support surface under each object centre (m).

    The bench is 0; a fixture's top counts inside its footprint; inside a rack hole the hole's
    floor counts instead of the rack's top.
    """
    return _support_top(_surfaces(spec, layout), xy)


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
        self._layout_ref: dict[str, np.ndarray] | None = None
        self._surf: list[_Surface] = []
        self._table_lo = self._table_hi = np.zeros((n_envs, 2))

    def _prepare(self, layout: dict[str, np.ndarray]) -> list[_Surface]:
        # a layout dict is fixed between resets: derive what the tests need once per dict
        if layout is not self._layout_ref:
            self._surf = _surfaces(self.spec, layout)
            ext = layout["table_extent_m"]
            self._table_lo = ext[:, [0, 2]].copy()
            self._table_hi = ext[:, [1, 3]].copy()
            self._layout_ref = layout
        return self._surf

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
        safety, s = self.spec.safety, self.spec.success
        surfaces = self._prepare(layout)
        cos_t = axis_cos(object_quat)
        left, right = finger_contacts[:, 0], finger_contacts[:, 1]
        grasped = left & right
        released = ~(left | right)
        bottom = lowest_point_z(
            object_pos, cos_t, layout["object_radius_m"], layout["object_height_m"]
        )
        xy = object_pos[:, :2]
        top = _support_top(surfaces, xy)
        above = bottom - top
        lifted = above > safety.drop_height_m  # not resting on the support beneath
        held = (self.held | grasped) & ~(released & ~lifted)
        table_top = layout["table_top_m"]
        off_table = ((xy < self._table_lo) | (xy > self._table_hi)).any(axis=1) | (
            object_pos[:, 2] < table_top
        )
        fell_from_grip = held & ~grasped & lifted & (object_linvel[:, 2] < -safety.drop_speed_mps)
        drop = fell_from_grip | off_table | (bottom < table_top + safety.bench_contact_m)
        tilt = cos_t < self._cos_tilt
        violation = drop | tilt
        kind: list[str | None] = [
            "drop" if d else ("tilt" if t else None) for d, t in zip(drop.tolist(), tilt.tolist())
        ]

        diff = object_pos - goal_pos
        goal_dist = np.sqrt((diff * diff).sum(axis=1))
        extras: dict[str, np.ndarray] = {}
        if s.kind == "held_at_goal":
            cond = grasped & (goal_dist <= s.goal_tol_m)
        elif s.kind == "placed_at_goal":
            cond = released & (cos_t >= self._cos_upright) & (goal_dist <= s.goal_tol_m)
        else:  # seated
            slot = layout["slot_m"]
            off = xy - slot[:, :2]
            seated = ((off * off).sum(axis=1) <= s.seat_xy_tol_m**2) & (
                np.abs(bottom - slot[:, 2]) <= s.seat_z_tol_m
            )
            seated &= cos_t >= self._cos_upright
            extras["seated"] = seated
            cond = released & seated
        if advance:
            count = (self.count + 1) * cond
            self.held, self.count = held, count
        else:
            count, held = self.count.copy(), self.held.copy()
        extras.update(
            tilt_deg=np.degrees(np.arccos(np.minimum(np.maximum(cos_t, -1.0), 1.0))),
            height_above_support_m=above,
            support_top_m=top,
            goal_dist_m=goal_dist,
            held=held,
            released=released,
            success_count=count,
        )
        return StepVerdict(
            success=count >= s.hold_steps, violation=violation, kind=kind, extras=extras
        )
