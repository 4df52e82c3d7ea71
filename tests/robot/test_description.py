"""The FP3 description: what ships, what it says, and how a bad file is reported."""

from __future__ import annotations

import importlib.resources
import math
from pathlib import Path

import pydantic
import pytest

from safechem_core.errors import ConfigError
from safechem_core.robot import DEFAULT_DESCRIPTION_PATH, RobotDescription, load_description


def test_default_is_the_fp3_shipped_in_the_package() -> None:
    d = load_description()
    assert d.name == "fp3"
    assert load_description() is d  # cached
    assert load_description(DEFAULT_DESCRIPTION_PATH) is d
    # found through the package resources, i.e. also from an installed wheel
    res = importlib.resources.files("safechem_core.robot").joinpath("fp3.toml")
    assert res.is_file()
    assert Path(str(res)).resolve() == DEFAULT_DESCRIPTION_PATH.resolve()
    pyproject = (Path(__file__).parents[2] / "pyproject.toml").read_text()
    assert '"*.toml"' in pyproject  # package-data ships it


def test_fp3_figures() -> None:
    # Franka's FR3 / FP3 datasheet (DH table, limits), typed in again
    d = load_description()
    assert d.dh_a == (0.0, 0.0, 0.0, 0.0825, -0.0825, 0.0, 0.088)
    assert d.dh_d == (0.333, 0.0, 0.316, 0.0, 0.384, 0.0, 0.0)
    assert d.dh_alpha == pytest.approx(
        (0, -math.pi / 2, math.pi / 2, math.pi / 2, -math.pi / 2, math.pi / 2, math.pi / 2),
        abs=1e-15,
    )
    assert (d.flange_d, d.tcp_offset, d.finger_offset) == (0.107, 0.1034, 0.0584)
    assert d.hand_rot_z == pytest.approx(-math.pi / 4, abs=1e-15)
    assert d.joint_upper[3] == -0.1518 and d.joint_lower[5] == 0.5445
    assert d.joint_torque_limit == (87.0,) * 4 + (12.0,) * 3
    assert d.home == pytest.approx((0, 0, 0, -math.pi / 2, 0, math.pi / 2, -math.pi / 4))
    assert d.kv == pytest.approx(tuple(k / 10 for k in d.kp))
    assert [link.name for link in d.links] == [f"link{i}" for i in range(1, 8)]
    masses = (2.92747, 2.93554, 2.2449, 2.6156, 2.32712, 1.81704, 0.627143)
    assert tuple(link.mass for link in d.links) == masses
    assert d.hand.mass == 0.73 and d.fingers.mass == 0.015
    assert d.fingers.travel == 0.04 and d.fingers.max_width == 0.08
    assert d.fingers.grasp_force == 70.0
    assert all(link.collision for link in d.links)
    for lo, hi, clo, chi in zip(d.joint_lower, d.joint_upper, d.command_lower, d.command_upper):
        assert clo == pytest.approx(lo + d.joint_limit_margin) and chi < hi


def test_description_is_immutable() -> None:
    d = load_description()
    with pytest.raises(pydantic.ValidationError):
        d.name = "other"  # type: ignore[misc]


def _write_variant(tmp_path: Path, old: str, new: str) -> Path:
    text = DEFAULT_DESCRIPTION_PATH.read_text(encoding="utf-8")
    assert old in text
    path = tmp_path / "robot.toml"
    path.write_text(text.replace(old, new, 1), encoding="utf-8")
    return path


def test_a_variant_file_loads(tmp_path: Path) -> None:
    path = _write_variant(tmp_path, 'name = "fp3"', 'name = "fp3_variant"')
    d = load_description(path)
    assert isinstance(d, RobotDescription) and d.name == "fp3_variant"


@pytest.mark.parametrize(
    ("old", "new", "match"),
    [
        ("dh_a = [0.0, 0.0, 0.0, 0.0825,", "dh_a = [0.0, 0.0, 0.0825,", "dh_a"),
        ('name = "fp3"', 'name = "fp3"\ncolour = "red"', "colour"),
        ("mass = 2.92747", "mass = -1.0", "mass"),
        ("joint_upper = [2.7437,", "joint_upper = [-2.8,", "joint1"),
        (
            "inertia = [0.0239286, 0.0227246, 0.00610634]",
            "inertia = [0.001, 0.001, 0.01]",
            "triangle",
        ),
        (
            '{ kind = "capsule", fromto = [0.0, 0.0, 0.0, 0.0, -0.19, 0.0], radius = 0.06 }',
            '{ kind = "capsule", fromto = [0.0, 0.0, 0.0, 0.0, -0.19, 0.0] }',
            "radius",
        ),
    ],
)
def test_invalid_files_name_the_problem(tmp_path: Path, old: str, new: str, match: str) -> None:
    path = _write_variant(tmp_path, old, new)
    with pytest.raises(ConfigError, match=match) as info:
        load_description(path)
    assert str(path) in str(info.value)


def test_missing_and_malformed_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="does not exist"):
        load_description(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = [", encoding="utf-8")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_description(bad)
