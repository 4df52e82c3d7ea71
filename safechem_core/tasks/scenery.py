"""Engine-free geometry of a task's scenery: fixtures as boxes / cylinders, colours, cameras.

Every simulator builds the same bench, fixtures and viewpoints from these records, so the
scenes agree to the last millimetre. A fixture's frame is the centre of its footprint on the
bench (z = 0), axis-aligned; primitive positions are in that frame (m).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from .spec import FixtureSpec

__all__ = [
    "CAMERAS",
    "CAMERA_FOVY_DEG",
    "PLATE_THICKNESS_M",
    "RGBA",
    "Primitive",
    "fixture_primitives",
]

#: the pan / top plate of a balance or hotplate: a 10 mm disc on the housing
PLATE_THICKNESS_M = 0.01

RGBA: dict[str, tuple[float, float, float, float]] = {
    "table": (0.55, 0.45, 0.35, 1.0),
    "floor": (0.3, 0.3, 0.32, 1.0),
    "stand": (0.6, 0.62, 0.65, 1.0),
    "balance": (0.85, 0.85, 0.82, 1.0),
    "pan": (0.75, 0.75, 0.78, 1.0),
    "hotplate": (0.9, 0.9, 0.9, 1.0),
    "plate": (0.65, 0.65, 0.68, 1.0),
    "rack": (0.2, 0.45, 0.8, 1.0),
    "vial": (0.7, 0.85, 0.95, 0.6),
    "beaker": (0.75, 0.9, 0.95, 0.6),
}

#: render viewpoints: name -> (eye (3,), target (3,)) in the base frame (m), vertical fov 45°
CAMERAS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "overview": ((1.55, 0.0, 1.05), (0.4, 0.0, 0.2)),
    "side": ((0.5, -1.45, 0.6), (0.45, 0.0, 0.22)),
}
CAMERA_FOVY_DEG = 45.0


@dataclass(frozen=True)
class Primitive:
    """One axis-aligned collision shape of a fixture.

    Attributes:
        kind: ``"box"`` or ``"cylinder"`` (axis along z).
        half_size: box: (hx, hy, hz); cylinder: (radius, half height, 0) (m).
        pos: `(3,)` centre in the fixture frame (m).
        colour: key of `RGBA`.
    """

    kind: Literal["box", "cylinder"]
    half_size: tuple[float, float, float]
    pos: tuple[float, float, float]
    colour: str


def _rack(fixture: FixtureSpec) -> list[Primitive]:
    assert fixture.slot_radius_m is not None and fixture.slot_pitch_m is not None
    assert fixture.n_slots is not None
    fx, fy = fixture.footprint_m
    top, floor = fixture.top_height_m, fixture.slot_floor_m
    r, pitch, k = fixture.slot_radius_m, fixture.slot_pitch_m, fixture.n_slots // 2
    wall_h = (top - floor) / 2
    zc = floor + wall_h
    out = [Primitive("box", (fx / 2, fy / 2, floor / 2), (0.0, 0.0, floor / 2), "rack")]
    side = (fx / 2 - r) / 2  # the two long walls on either side of the row of holes
    for sx in (-1.0, 1.0):
        out.append(Primitive("box", (side, fy / 2, wall_h), (sx * (r + side), 0.0, zc), "rack"))
    # separators between holes, and the two end walls
    edges = [(-fy / 2, -k * pitch - r)]
    edges += [((i - 1) * pitch + r, i * pitch - r) for i in range(-k + 1, k + 1)]
    edges += [(k * pitch + r, fy / 2)]
    for lo, hi in edges:
        out.append(Primitive("box", (r, (hi - lo) / 2, wall_h), (0.0, (lo + hi) / 2, zc), "rack"))
    return out


def fixture_primitives(fixture: FixtureSpec) -> list[Primitive]:
    """The shapes of one fixture: a housing box, plus a disc (pan / plate) or, for a rack, a
    floor slab, two long walls and the separators between its square holes."""
    if fixture.kind == "rack":
        return _rack(fixture)
    fx, fy = fixture.footprint_m
    top = fixture.top_height_m
    if fixture.plate_radius_m is None:
        return [Primitive("box", (fx / 2, fy / 2, top / 2), (0.0, 0.0, top / 2), fixture.kind)]
    t = PLATE_THICKNESS_M
    disc = "pan" if fixture.kind == "balance" else "plate"
    return [
        Primitive("box", (fx / 2, fy / 2, (top - t) / 2), (0.0, 0.0, (top - t) / 2), fixture.kind),
        Primitive("cylinder", (fixture.plate_radius_m, t / 2, 0.0), (0.0, 0.0, top - t / 2), disc),
    ]
