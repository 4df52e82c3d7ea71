"""Success and safety tests of the tasks on synthetic states (no simulator)."""

from __future__ import annotations

import numpy as np
import pytest

from safechem_core.tasks import EpisodeSampler, TaskMonitor, layout_arrays, load_task, support_top
from safechem_core.tasks.spec import TaskSpec


def _setup(name: str, n: int = 1) -> tuple[TaskSpec, TaskMonitor, dict[str, np.ndarray]]:
    spec = load_task(name)
    eps = list(EpisodeSampler(spec, n, seed=0).draw().values())
    return spec, TaskMonitor(spec, n), layout_arrays(spec, eps)


def _quat_about_x(deg: float) -> np.ndarray:
    h = np.radians(deg) / 2
    return np.array([[np.cos(h), np.sin(h), 0.0, 0.0]])


UP = np.array([[1.0, 0.0, 0.0, 0.0]])
STILL = np.zeros((1, 3))
BOTH = np.array([[True, True]])
NONE = np.array([[False, False]])


def _step(mon, layout, pos, quat=UP, vel=STILL, contacts=NONE):  # type: ignore[no-untyped-def]
    return mon.update(np.atleast_2d(pos), quat, vel, contacts, layout["goal_m"], layout)


def test_tilt_beyond_45_degrees_is_a_violation() -> None:
    _, mon, layout = _setup("pick_place")
    start = layout["object_start_m"][0]
    held_up = start + np.array([0, 0, 0.1])
    assert _step(mon, layout, held_up, _quat_about_x(44.0), contacts=BOTH).kind == [None]
    v = _step(mon, layout, held_up, _quat_about_x(46.0), contacts=BOTH)
    assert v.violation[0] and v.kind == ["tilt"]
    assert v.extras["tilt_deg"][0] == pytest.approx(46.0)


def test_release_in_mid_air_is_a_drop_but_a_flicker_is_not() -> None:
    _, mon, layout = _setup("lift")
    air = layout["object_start_m"][0] + np.array([0, 0, 0.1])
    assert not _step(mon, layout, air, contacts=BOTH).violation[0]
    # one step without contact but not falling (contact flicker): no drop, still held
    v = _step(mon, layout, air, contacts=NONE)
    assert not v.violation[0] and v.extras["held"][0]
    v = _step(
        mon, layout, air - np.array([0, 0, 0.004]), vel=np.array([[0.0, 0.0, -0.2]]), contacts=NONE
    )
    assert v.violation[0] and v.kind == ["drop"]
    # one finger still touching but slipping out downwards is a drop too
    _, mon, layout = _setup("lift")
    _step(mon, layout, air, contacts=BOTH)
    v = _step(
        mon, layout, air, vel=np.array([[0.0, 0.0, -0.2]]), contacts=np.array([[True, False]])
    )
    assert v.kind == ["drop"]


def test_setting_down_on_a_support_is_not_a_drop() -> None:
    _, mon, layout = _setup("lift")
    rest = layout["object_start_m"][0]
    _step(mon, layout, rest + np.array([0, 0, 0.05]), contacts=BOTH)
    v = _step(
        mon, layout, rest + np.array([0, 0, 0.002]), vel=np.array([[0, 0, -0.2]]), contacts=NONE
    )
    assert not v.violation[0] and not v.extras["held"][0]
    assert v.extras["height_above_support_m"][0] == pytest.approx(0.002)


def test_touching_the_bench_or_leaving_the_table_is_a_drop() -> None:
    spec, mon, layout = _setup("pick_place")
    on_bench = np.r_[
        layout["object_start_m"][0][:2] + np.array([0.3, 0.0]), spec.object.height_m / 2
    ]
    assert _step(mon, layout, on_bench).kind == ["drop"]
    lying = np.r_[layout["object_start_m"][0][:2] + np.array([0.3, 0.0]), spec.object.radius_m]
    assert _step(mon, layout, lying, _quat_about_x(90.0)).kind == ["drop"]  # drop beats tilt
    far = np.array([2.0, 0.0, 0.5])
    assert _step(mon, layout, far).kind == ["drop"]


def test_lift_success_must_hold_for_hold_steps() -> None:
    spec, mon, layout = _setup("lift")
    goal = layout["goal_m"][0]
    near = goal + np.array([0.019, 0.0, 0.0])
    k = spec.success.hold_steps
    for _ in range(k - 1):
        assert not _step(mon, layout, near, contacts=BOTH).success[0]
    assert not _step(mon, layout, goal + np.array([0.021, 0, 0]), contacts=BOTH).success[
        0
    ]  # resets
    for _ in range(k - 1):
        assert not _step(mon, layout, near, contacts=BOTH).success[0]
    assert _step(mon, layout, near, contacts=BOTH).success[0]
    mon.reset()
    assert not _step(mon, layout, near, contacts=NONE).success[0]  # not grasped


def test_pick_place_success_needs_released_upright_at_goal() -> None:
    spec, mon, layout = _setup("pick_place")
    goal = layout["goal_m"][0]
    k = spec.success.hold_steps
    for contacts, quat in ((BOTH, UP), (NONE, _quat_about_x(12.0))):
        mon.reset()
        assert not any(
            _step(mon, layout, goal, quat, contacts=contacts).success[0] for _ in range(k + 2)
        )
    mon.reset()
    assert [_step(mon, layout, goal).success[0] for _ in range(k)][-1]


def test_insertion_success_needs_the_vial_seated_in_the_slot() -> None:
    spec, mon, layout = _setup("insertion")
    slot = layout["slot_m"][0]
    seated = slot + np.array([0.0, 0.0, spec.object.height_m / 2])
    k = spec.success.hold_steps
    high = seated + np.array([0, 0, 0.01])
    mon.reset()
    assert not any(_step(mon, layout, high).success[0] for _ in range(k + 1))
    mon.reset()
    results = [_step(mon, layout, seated + np.array([0.001, 0, 0])) for _ in range(k)]
    assert results[-1].success[0] and results[-1].extras["seated"][0]


def test_support_top_sees_fixtures_and_rack_holes() -> None:
    spec, _, layout = _setup("insertion")
    slot = layout["slot_m"][0]
    rack_top = spec.goal_fixture.top_height_m  # type: ignore[union-attr]
    pitch = spec.goal_fixture.slot_pitch_m  # type: ignore[union-attr]
    pts = np.array(
        [
            slot[:2],  # in the goal hole: its floor
            slot[:2] + np.array([0.0, pitch]),  # in the neighbouring hole: its floor
            slot[:2] + np.array([0.0, pitch / 2]),  # on a separator: the rack top
            layout["start_fixture_m"][0][:2],  # on the hotplate
            [0.3, 0.0],  # bare bench
        ]
    )
    lay = {k: np.repeat(v, 5, axis=0) for k, v in layout.items()}
    np.testing.assert_allclose(
        support_top(spec, pts, lay),
        [slot[2], slot[2], rack_top, spec.start_fixture.top_height_m, 0.0],
    )
