"""The built-in task specs: catalogue figures, geometry the tasks rely on, loader errors."""

from __future__ import annotations

import pytest

from safechem_core.errors import ConfigError
from safechem_core.tasks import TASK_NAMES, load_task, load_task_file, task_from_dict


def test_all_builtin_tasks_load() -> None:
    assert TASK_NAMES == ("lift", "pick_place", "insertion")
    for name in TASK_NAMES:
        spec = load_task(name)
        assert spec.name == name
        assert spec.max_episode_steps == {"lift": 300, "pick_place": 600, "insertion": 500}[name]


def test_glassware_and_instruments_are_the_nominal_figures() -> None:
    vial = load_task("lift").object
    assert (vial.radius_m * 2, vial.height_m, vial.mass_kg) == (0.028, 0.061, 0.020)
    beaker = load_task("pick_place").object
    assert (beaker.radius_m * 2, beaker.height_m, beaker.mass_kg) == (0.050, 0.070, 0.060)
    pp = load_task("pick_place")
    assert pp.start_fixture.kind == "balance" and pp.start_fixture.top_height_m == 0.09
    assert pp.goal_fixture is not None and pp.goal_fixture.kind == "hotplate"
    assert pp.goal_fixture.top_height_m == 0.11
    assert pp.goal_fixture.plate_radius_m == pytest.approx(0.135 / 2)
    for spec in (vial, beaker, pp.start_fixture, pp.goal_fixture):
        assert "manufacturer nominal dimensions" in spec.source


def test_rack_holes_support_half_the_vial() -> None:
    spec = load_task("insertion")
    rack = spec.goal_fixture
    assert rack is not None and rack.kind == "rack"
    assert rack.slot_depth_m == pytest.approx(spec.object.height_m / 2)
    assert rack.slot_radius_m is not None and rack.slot_radius_m > spec.object.radius_m
    assert spec.start_fixture.kind == "hotplate" and spec.grasp.kind == "top"


def test_regions_are_0p2_m_squares_in_front_of_the_base() -> None:
    for name in TASK_NAMES:
        spec = load_task(name)
        for region in (spec.start_region, spec.goal_region):
            assert region.size_m == (0.2, 0.2)
            assert 0.45 - 1e-9 <= region.low[0] and region.high[0] <= 0.65 + 1e-9
        assert spec.grasp.kind == ("top" if name == "insertion" else "side")


def test_fixtures_of_a_task_can_never_overlap() -> None:
    for name in ("pick_place", "insertion"):
        spec = load_task(name)
        assert spec.goal_fixture is not None
        # closest approach in y of the two regions' centres minus both half widths
        gap = (spec.start_region.low[1] - spec.goal_region.high[1]) - (
            spec.start_fixture.footprint_m[1] + spec.goal_fixture.footprint_m[1]
        ) / 2
        assert gap > 0.0, f"{name}: fixtures may overlap by {-gap:.3f} m"


def test_load_task_returns_a_private_copy() -> None:
    a = load_task("lift")
    a.max_episode_steps = 7
    assert load_task("lift").max_episode_steps == 300


def test_unknown_task_and_bad_fields_are_clear_errors(tmp_path) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ConfigError, match="built-in tasks are"):
        load_task("pour")
    data = {
        "name": "t",
        "description": "",
        "object": "vial_20ml",
        "start_fixture": "lab_jack",
        "lift_height_m": 0.1,
        "max_episode_steps": 10,
        "start_region": {"center_m": [0.55, 0.0]},
        "goal_region": {"center_m": [0.55, 0.0]},
        "grasp": {"kind": "side", "height_above_bottom_m": 0.03},
        "success": {"kind": "held_at_goal"},
    }
    assert task_from_dict(data).object.name == "vial_20ml"
    with pytest.raises(ConfigError, match="max_episod_steps"):
        task_from_dict({**data, "max_episod_steps": 3})
    with pytest.raises(ConfigError, match="not in the catalogue"):
        task_from_dict({**data, "object": "flask"})
    with pytest.raises(ConfigError, match="above the object's top"):
        task_from_dict({**data, "grasp": {"kind": "side", "height_above_bottom_m": 0.2}})
    bad = tmp_path / "bad.toml"
    bad.write_text("name = [", encoding="utf-8")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_task_file(bad)
