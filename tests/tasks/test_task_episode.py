"""Episode randomisation: per-env SeedSequence streams, continuation, masks, coverage."""

from __future__ import annotations

import numpy as np
import pytest

from safechem_core.tasks import (
    TASK_NAMES,
    Episode,
    EpisodeSampler,
    draw_episode,
    layout_arrays,
    load_task,
)


def _reference_xy(seed: int, n_envs: int, i: int, draws: int) -> np.ndarray:
    """(draws, 4) start xy + goal xy of env i straight from SeedSequence(seed).spawn(n)."""
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(n_envs)[i])
    return np.array([rng.uniform(size=4) for _ in range(draws)])


def _unit(ep: Episode, spec) -> np.ndarray:  # type: ignore[no-untyped-def]
    """The episode's start and goal xy mapped back to [0, 1) within their regions."""
    s, g = spec.start_region, spec.goal_region
    return np.array(
        [
            (ep.object_start_m[0] - s.low[0]) / s.size_m[0],
            (ep.object_start_m[1] - s.low[1]) / s.size_m[1],
            (ep.goal_m[0] - g.low[0]) / g.size_m[0],
            (ep.goal_m[1] - g.low[1]) / g.size_m[1],
        ]
    )


def test_env_streams_are_seedsequence_spawns_and_continue() -> None:
    spec = load_task("pick_place")
    sampler = EpisodeSampler(spec, n_envs=3, seed=None)
    first = sampler.draw(seed=7)
    second = sampler.draw()  # no seed: each env continues its own stream
    for i in range(3):
        ref = _reference_xy(7, 3, i, draws=2)
        np.testing.assert_allclose(_unit(first[i], spec), ref[0], atol=1e-12)
        np.testing.assert_allclose(_unit(second[i], spec), ref[1], atol=1e-12)


def test_same_seed_same_episodes_and_envs_differ() -> None:
    spec = load_task("insertion")
    a = EpisodeSampler(spec, 4, seed=0).draw(seed=11)
    b = EpisodeSampler(spec, 4, seed=5).draw(seed=11)
    assert a == b
    assert len({e.object_start_m for e in a.values()}) == 4


def test_constructor_seed_is_the_first_unseeded_reset() -> None:
    spec = load_task("lift")
    assert EpisodeSampler(spec, 2, seed=3).draw() == EpisodeSampler(spec, 2).draw(seed=3)


def test_masked_draw_touches_only_masked_streams() -> None:
    spec = load_task("lift")
    sampler = EpisodeSampler(spec, 3, seed=0)
    sampler.draw(seed=1)
    only = sampler.draw(mask=np.array([False, True, False]))
    assert list(only) == [1]
    rest = sampler.draw()  # env 0 and 2 are at their second draw, env 1 at its third
    ref0 = _reference_xy(1, 3, 0, draws=2)
    ref1 = _reference_xy(1, 3, 1, draws=3)
    np.testing.assert_allclose(_unit(rest[0], spec), ref0[1], atol=1e-12)
    np.testing.assert_allclose(_unit(rest[1], spec), ref1[2], atol=1e-12)
    with pytest.raises(ValueError, match=r"expected \(3,\)"):
        sampler.draw(mask=np.ones(2, dtype=bool))


@pytest.mark.parametrize("name", TASK_NAMES)
def test_hundred_seeds_span_the_regions(name: str) -> None:
    spec = load_task(name)
    eps = [EpisodeSampler(spec, 1).draw(seed=s)[0] for s in range(100)]
    start = np.array([e.object_start_m[:2] for e in eps])
    goal = np.array([e.goal_m[:2] for e in eps])
    for pts, region in ((start, spec.start_region), (goal, spec.goal_region)):
        lo, hi = np.asarray(region.low), np.asarray(region.high)
        assert np.all(pts >= lo) and np.all(pts <= hi)
        np.testing.assert_array_less(pts.min(axis=0) - lo, 0.015)
        np.testing.assert_array_less(hi - pts.max(axis=0), 0.015)


def test_heights_and_fixture_positions_follow_the_spec() -> None:
    rng = np.random.default_rng(0)
    lift = load_task("lift")
    e = draw_episode(lift, rng)
    half = lift.object.height_m / 2
    assert e.object_start_m[2] == pytest.approx(lift.start_fixture.top_height_m + half)
    assert lift.lift_height_m is not None
    assert e.goal_m[2] == pytest.approx(e.object_start_m[2] + lift.lift_height_m)
    assert e.start_fixture_m[:2] == e.object_start_m[:2] and e.goal_fixture_m is None
    ins = load_task("insertion")
    e = draw_episode(ins, rng)
    assert ins.goal_fixture is not None and e.slot_m is not None
    assert e.slot_m[2] == pytest.approx(ins.goal_fixture.top_height_m - ins.object.height_m / 2)
    assert e.goal_m[2] == pytest.approx(e.slot_m[2] + ins.object.height_m / 2)
    assert e.goal_fixture_m is not None and e.goal_fixture_m[:2] == e.slot_m[:2]


def test_episode_record_round_trips_and_layout_shapes() -> None:
    spec = load_task("insertion")
    eps = list(EpisodeSampler(spec, 5, seed=0).draw().values())
    for e in eps:
        assert Episode.model_validate_json(e.model_dump_json()) == e
    layout = layout_arrays(spec, eps)
    for key, value in layout.items():
        assert value.shape[0] == 5, key
    assert layout["slot_m"].shape == (5, 3) and layout["goal_m"].shape == (5, 3)
    np.testing.assert_allclose(layout["object_radius_m"], spec.object.radius_m)
