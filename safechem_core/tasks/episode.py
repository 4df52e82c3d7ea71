"""Episode randomisation: what is drawn at reset, from which stream, and the scene layout.

Every random quantity of an episode is drawn here, by the SDK, from a per-env
`numpy.random.Generator`; simulators only build what an `Episode` record says. Env ``i`` of a
batch reset with seed ``s`` uses the stream ``SeedSequence(s, spawn_key=(i,))``, which is
exactly ``SeedSequence(s).spawn(n)[i]``; a reset without a seed continues each env's stream.
So one seed gives the same episodes in every simulator, and an `Episode` record replays one
exactly.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydantic import Field

from ..schemas import StrictModel
from .spec import FixtureSpec, TaskSpec

Vec3 = tuple[float, float, float]


class Episode(StrictModel):
    """The drawn parameters of one env's episode (base frame, m); replayable by any engine.

    `object_start_m` and `goal_m` are object-centre positions (the object's frame is at the
    centre of its cylinder). Fixture positions are the centre of their footprint on the bench
    (z = 0); the fixtures are axis-aligned.
    """

    task: str
    object_start_m: Vec3 = Field(description="object centre at rest on the start fixture")
    goal_m: Vec3 = Field(description="goal position of the object centre")
    start_fixture_m: Vec3 = Field(description="start fixture footprint centre on the bench")
    goal_fixture_m: Vec3 | None = Field(None, description="goal fixture footprint centre")
    slot_m: Vec3 | None = Field(None, description="goal slot: centre of its floor (racks)")


def _uniform_xy(rng: np.random.Generator, low: Sequence[float], high: Sequence[float]) -> tuple:
    x, y = rng.uniform(np.asarray(low), np.asarray(high))
    return float(x), float(y)


def draw_episode(spec: TaskSpec, rng: np.random.Generator) -> Episode:
    """Draw one episode: object start (x, y), then goal (x, y), each uniform in its region.

    The draw order is part of the contract (two `rng.uniform` calls of size 2, in this order).
    """
    start = _uniform_xy(rng, spec.start_region.low, spec.start_region.high)
    goal = _uniform_xy(rng, spec.goal_region.low, spec.goal_region.high)
    return episode_at(spec, start, goal)


def episode_at(spec: TaskSpec, start_xy: Sequence[float], goal_xy: Sequence[float]) -> Episode:
    """The episode whose object starts at `start_xy` and whose goal is at `goal_xy` (m)."""
    sx, sy = float(start_xy[0]), float(start_xy[1])
    gx, gy = float(goal_xy[0]), float(goal_xy[1])
    half_h = spec.object.height_m / 2
    start_top = spec.start_fixture.top_height_m
    slot: Vec3 | None = None
    goal_fixture: Vec3 | None = None
    if spec.goal_fixture is None:
        assert spec.lift_height_m is not None
        goal: Vec3 = (gx, gy, start_top + spec.lift_height_m + half_h)
    elif spec.goal_fixture.kind == "rack":
        floor = spec.goal_fixture.slot_floor_m
        slot = (gx, gy, floor)
        goal_fixture = (gx, gy, 0.0)
        goal = (gx, gy, floor + half_h)
    else:
        goal_fixture = (gx, gy, 0.0)
        goal = (gx, gy, spec.goal_fixture.top_height_m + half_h)
    return Episode(
        task=spec.name,
        object_start_m=(sx, sy, start_top + half_h),
        goal_m=goal,
        start_fixture_m=(sx, sy, 0.0),
        goal_fixture_m=goal_fixture,
        slot_m=slot,
    )


def corner_episodes(spec: TaskSpec) -> list[Episode]:
    """The 16 episodes with the start and the goal at corners of their regions (stress cases
    for reach and clearance)."""
    s, g = spec.start_region, spec.goal_region
    starts = [(x, y) for x in (s.low[0], s.high[0]) for y in (s.low[1], s.high[1])]
    goals = [(x, y) for x in (g.low[0], g.high[0]) for y in (g.low[1], g.high[1])]
    return [episode_at(spec, a, b) for a in starts for b in goals]


def env_stream(seed: int, index: int) -> np.random.Generator:
    """The generator of env `index` of a batch reset with `seed`."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(index,)))


class EpisodeSampler:
    """Per-env episode streams for a batch of `n_envs` environments.

    Args:
        spec: the task.
        n_envs: batch size.
        seed: the stream used by the first reset without a seed (None: fresh OS entropy).
    """

    def __init__(self, spec: TaskSpec, n_envs: int, seed: int | None = None) -> None:
        self.spec = spec
        self.n_envs = n_envs
        root = seed if seed is not None else int(np.random.SeedSequence().entropy)  # type: ignore[arg-type]
        self._rngs = [env_stream(root, i) for i in range(n_envs)]

    def draw(
        self, seed: int | np.ndarray | None = None, mask: np.ndarray | None = None
    ) -> dict[int, Episode]:
        """New episodes for the envs in `mask` (all when None): ``{env_index: Episode}``.

        With an int `seed`, those envs restart their streams from ``(seed, index)``; with an
        int array `(n_envs,)`, env i restarts from ``(seed[i], 0)`` — the episode a single env
        reset with ``seed[i]`` gets, whatever slot it runs in; without, they continue.
        """
        per_env: np.ndarray | None = None
        if seed is not None and np.ndim(seed) == 1:
            per_env = np.asarray(seed)
            if per_env.shape != (self.n_envs,) or per_env.dtype.kind not in "iu":
                raise ValueError(
                    f"seed array has shape {per_env.shape} and dtype {per_env.dtype}; expected "
                    f"({self.n_envs},) ints, one episode seed per env"
                )
            if np.any(per_env < 0):
                raise ValueError(f"seeds must be >= 0; got {per_env.tolist()}")
        idx: list[int]
        if mask is None:
            idx = list(range(self.n_envs))
        else:
            m = np.asarray(mask, dtype=bool)
            if m.shape != (self.n_envs,):
                raise ValueError(
                    f"mask has shape {m.shape}; expected ({self.n_envs},) bool, one per env"
                )
            idx = np.flatnonzero(m).tolist()
        out: dict[int, Episode] = {}
        for i in idx:
            if per_env is not None:
                self._rngs[i] = env_stream(int(per_env[i]), 0)
            elif seed is not None:
                self._rngs[i] = env_stream(int(seed), i)
            out[i] = draw_episode(self.spec, self._rngs[i])
        return out


def _fixture_layout(prefix: str, fixture: FixtureSpec, n: int) -> dict[str, np.ndarray]:
    out = {
        f"{prefix}_top_m": np.full(n, fixture.top_height_m),
        f"{prefix}_footprint_m": np.tile(np.asarray(fixture.footprint_m, dtype=float), (n, 1)),
        f"{prefix}_plate_radius_m": np.full(n, fixture.plate_radius_m or np.nan),
    }
    return out


def layout_arrays(spec: TaskSpec, episodes: Sequence[Episode]) -> dict[str, np.ndarray]:
    """Per-env scene facts for `TaskState.layout`, each an `(n_envs, ...)` float array.

    Keys: ``object_radius_m``, ``object_height_m``, ``object_mass_kg`` `(n,)`;
    ``object_start_m``, ``goal_m`` `(n, 3)`; ``start_fixture_m`` `(n, 3)` (footprint centre
    on the bench), ``start_top_m`` `(n,)` (its support surface height),
    ``start_footprint_m`` `(n, 2)`, ``start_plate_radius_m`` `(n,)` (NaN: none); the same
    with ``goal_`` for a goal fixture; for a rack ``slot_m`` `(n, 3)` (goal hole floor
    centre), ``slot_radius_m``, ``slot_depth_m`` `(n,)`, ``slot_pitch_m``, ``n_slots``;
    ``table_top_m`` `(n,)` (0) and ``table_extent_m`` `(n, 4)` (x_min, x_max, y_min, y_max).
    """
    n = len(episodes)
    obj = spec.object
    t = spec.table
    extent = (
        t.center_m[0] - t.size_m[0] / 2,
        t.center_m[0] + t.size_m[0] / 2,
        t.center_m[1] - t.size_m[1] / 2,
        t.center_m[1] + t.size_m[1] / 2,
    )
    out: dict[str, np.ndarray] = {
        "object_radius_m": np.full(n, obj.radius_m),
        "object_height_m": np.full(n, obj.height_m),
        "object_mass_kg": np.full(n, obj.mass_kg),
        "object_start_m": np.array([e.object_start_m for e in episodes], dtype=float),
        "goal_m": np.array([e.goal_m for e in episodes], dtype=float),
        "start_fixture_m": np.array([e.start_fixture_m for e in episodes], dtype=float),
        "table_top_m": np.zeros(n),
        "table_extent_m": np.tile(np.asarray(extent, dtype=float), (n, 1)),
    }
    out.update(_fixture_layout("start", spec.start_fixture, n))
    gf = spec.goal_fixture
    if gf is not None:
        out["goal_fixture_m"] = np.array([e.goal_fixture_m for e in episodes], dtype=float)
        out.update(_fixture_layout("goal", gf, n))
        if gf.kind == "rack":
            assert gf.slot_radius_m is not None and gf.slot_depth_m is not None
            assert gf.slot_pitch_m is not None and gf.n_slots is not None
            out["slot_m"] = np.array([e.slot_m for e in episodes], dtype=float)
            out["slot_radius_m"] = np.full(n, gf.slot_radius_m)
            out["slot_depth_m"] = np.full(n, gf.slot_depth_m)
            out["slot_pitch_m"] = np.full(n, gf.slot_pitch_m)
            out["n_slots"] = np.full(n, float(gf.n_slots))
    return out
