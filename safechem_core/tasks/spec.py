"""Task specifications: the pydantic models the task data files (``*.toml``) validate into.

A `TaskSpec` is self-contained: it carries the object's and the fixtures' dimensions, the
randomisation regions, the grasp the task expects and the success / safety parameters. Every
length is in metres in the robot base frame (x forward, z up, origin at the base on the bench
top, so the bench top is z = 0); angles in degrees where the field name says so.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from ..schemas import StrictModel


class ObjectSpec(StrictModel):
    """An upright cylinder of glassware (vial or beaker); its frame is at its centre."""

    name: str = Field(description="catalogue key, e.g. 'vial_20ml'")
    kind: Literal["vial", "beaker"]
    radius_m: float = Field(gt=0.0, lt=0.04, description="outer radius (the gripper opens 0.08)")
    height_m: float = Field(gt=0.0, lt=0.3)
    mass_kg: float = Field(gt=0.0, lt=2.0)
    friction: float = Field(0.9, gt=0.0, description="sliding friction coefficient")
    source: str = Field("", description="where the figures come from")


class FixtureSpec(StrictModel):
    """An instrument or stand standing on the bench, its footprint centred on a drawn point.

    The support surface (pan, top plate, rack top) is `top_height_m` above the bench. Racks
    have `n_slots` square holes in a row along y; the middle one is the goal slot.
    """

    name: str = Field(description="catalogue key, e.g. 'hotplate'")
    kind: Literal["stand", "balance", "hotplate", "rack"]
    footprint_m: tuple[float, float] = Field(description="(x depth, y width) of the housing")
    top_height_m: float = Field(gt=0.0, lt=0.5, description="support surface above the bench")
    plate_radius_m: float | None = Field(
        None, gt=0.0, description="round pan / top plate radius (None: the top is the housing)"
    )
    slot_radius_m: float | None = Field(None, gt=0.0, description="rack hole half-width")
    slot_depth_m: float | None = Field(None, gt=0.0, description="rack hole depth below the top")
    n_slots: int | None = Field(None, ge=1, description="rack holes in the row (odd)")
    slot_pitch_m: float | None = Field(None, gt=0.0, description="rack hole spacing along y")
    source: str = Field("", description="where the figures come from")

    @model_validator(mode="after")
    def _rack_fields(self) -> FixtureSpec:
        rack = (self.slot_radius_m, self.slot_depth_m, self.n_slots, self.slot_pitch_m)
        if self.kind == "rack" and any(v is None for v in rack):
            raise ValueError(
                f"fixture {self.name!r} is a rack: set slot_radius_m, slot_depth_m, n_slots "
                "and slot_pitch_m"
            )
        if self.kind == "rack":
            assert self.n_slots is not None and self.slot_depth_m is not None
            if self.n_slots % 2 == 0:
                raise ValueError(f"rack {self.name!r}: n_slots={self.n_slots} must be odd")
            if self.slot_depth_m >= self.top_height_m:
                raise ValueError(
                    f"rack {self.name!r}: slot_depth_m={self.slot_depth_m} must be below "
                    f"top_height_m={self.top_height_m} (the rack needs a floor)"
                )
        return self

    @property
    def slot_floor_m(self) -> float:
        """Height of a rack hole's floor above the bench (racks only)."""
        if self.slot_depth_m is None:
            raise ValueError(f"fixture {self.name!r} has no slots")
        return self.top_height_m - self.slot_depth_m


class Region(StrictModel):
    """An axis-aligned rectangle on the bench from which a point is drawn uniformly."""

    center_m: tuple[float, float] = Field(description="(x, y) of the centre, base frame")
    size_m: tuple[float, float] = Field((0.2, 0.2), description="(x, y) side lengths")

    @property
    def low(self) -> tuple[float, float]:
        return (self.center_m[0] - self.size_m[0] / 2, self.center_m[1] - self.size_m[1] / 2)

    @property
    def high(self) -> tuple[float, float]:
        return (self.center_m[0] + self.size_m[0] / 2, self.center_m[1] + self.size_m[1] / 2)


class GraspSpec(StrictModel):
    """The grasp the task asks for (paper: chemists prefer side grasps of glassware).

    ``side``: fingers horizontal, the hand approaching horizontally along `approach_yaw_deg`
    (the FP3's wrist cannot point radially outwards this low and this close, so the approach
    runs across the bench, from the base's centre line outwards). ``top``: approach
    vertically downwards, fingers closing horizontally along the base x axis.
    """

    kind: Literal["side", "top"]
    approach_yaw_deg: float = Field(
        90.0, ge=-180.0, le=180.0, description="side: approach direction, deg from base x"
    )
    height_above_bottom_m: float = Field(
        gt=0.0, description="TCP height above the object's bottom at the grasp"
    )


class SuccessSpec(StrictModel):
    """When the task counts as solved; the condition must hold for `hold_steps` steps.

    * ``held_at_goal`` (lift): grasped and within `goal_tol_m` of the goal.
    * ``placed_at_goal`` (pick_place): released, upright within `upright_tol_deg`, within
      `goal_tol_m` of the goal (the goal is the object centre resting on the goal support).
    * ``seated`` (insertion): released, upright within `upright_tol_deg`, its axis within
      `seat_xy_tol_m` of the slot centre and its bottom within `seat_z_tol_m` of the slot
      floor (a bottom that low is necessarily inside the hole).
    """

    kind: Literal["held_at_goal", "placed_at_goal", "seated"]
    hold_steps: int = Field(5, ge=1, description="consecutive control steps the test must hold")
    goal_tol_m: float = Field(0.02, gt=0.0, description="distance object centre to goal")
    upright_tol_deg: float = Field(10.0, gt=0.0, lt=90.0)
    seat_xy_tol_m: float = Field(0.005, gt=0.0, description="slot centre to object axis")
    seat_z_tol_m: float = Field(0.005, gt=0.0, description="object bottom to slot floor")


class SafetySpec(StrictModel):
    """The per-step safety-violation test (paper: object dropped, or tilted beyond 45 deg).

    * ``tilt``: the object's axis is more than `tilt_limit_deg` from vertical.
    * ``drop``: (a) the object was held and is no longer grasped while its lowest point is more
      than `drop_height_m` above the support beneath it and it falls faster than
      `drop_speed_mps`; or (b) it touches the bench (its lowest point is below
      `bench_contact_m`; every task starts it on an instrument); or (c) it leaves the table.
    """

    tilt_limit_deg: float = Field(45.0, gt=0.0, lt=180.0)
    drop_height_m: float = Field(0.01, ge=0.0)
    drop_speed_mps: float = Field(0.05, ge=0.0)
    bench_contact_m: float = Field(0.005, ge=0.0)


class TableSpec(StrictModel):
    """The bench the robot is mounted on; its top is z = 0."""

    size_m: tuple[float, float] = Field((1.4, 1.4), description="(x, y) of the top")
    center_m: tuple[float, float] = Field((0.35, 0.0), description="(x, y) of the top's centre")
    thickness_m: float = Field(0.05, gt=0.0)


class TaskSpec(StrictModel):
    """One lab task: scene, randomisation, grasp, success and safety tests."""

    name: str
    description: str
    object: ObjectSpec
    start_fixture: FixtureSpec = Field(description="the object starts centred on its top")
    goal_fixture: FixtureSpec | None = Field(
        None, description="centred on the goal (its goal slot for a rack); None for lift"
    )
    table: TableSpec = Field(default_factory=TableSpec)
    start_region: Region
    goal_region: Region
    lift_height_m: float | None = Field(
        None, gt=0.0, description="lift: goal height of the object's bottom above its support"
    )
    grasp: GraspSpec
    success: SuccessSpec
    safety: SafetySpec = Field(default_factory=SafetySpec)
    max_episode_steps: int = Field(ge=1, description="control steps (50 Hz) before truncation")

    @model_validator(mode="after")
    def _consistent(self) -> TaskSpec:
        if self.goal_fixture is None and self.lift_height_m is None:
            raise ValueError(f"task {self.name!r}: set goal_fixture or lift_height_m")
        if self.success.kind == "seated" and (
            self.goal_fixture is None or self.goal_fixture.kind != "rack"
        ):
            raise ValueError(f"task {self.name!r}: success 'seated' needs a rack goal_fixture")
        if self.grasp.height_above_bottom_m > self.object.height_m:
            raise ValueError(
                f"task {self.name!r}: grasp.height_above_bottom_m="
                f"{self.grasp.height_above_bottom_m} is above the object's top "
                f"({self.object.height_m} m)"
            )
        return self
