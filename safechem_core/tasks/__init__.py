"""The simulator-agnostic lab tasks: ``lift``, ``pick_place``, ``insertion`` (spec/tasks/).

A task owns its scene layout, its randomisation, its success test and its safety-violation
test; a simulator builds the scene an `Episode` describes, applies joint targets and reports
state, and `TaskMonitor` turns that state into success / violation flags.

    spec = load_task("insertion")
    sampler = EpisodeSampler(spec, n_envs=4, seed=0)
    episodes = sampler.draw(seed=0)          # {env_index: Episode}
"""

from __future__ import annotations

from .episode import (
    Episode,
    EpisodeSampler,
    corner_episodes,
    draw_episode,
    env_stream,
    episode_at,
    layout_arrays,
)
from .monitor import VIOLATION_KINDS, StepVerdict, TaskMonitor, axis_cos, support_top
from .registry import TASK_NAMES, catalog, load_task, load_task_file, task_from_dict
from .spec import (
    FixtureSpec,
    GraspSpec,
    ObjectSpec,
    Region,
    SafetySpec,
    SuccessSpec,
    TableSpec,
    TaskSpec,
)

__all__ = [
    "TASK_NAMES",
    "VIOLATION_KINDS",
    "Episode",
    "EpisodeSampler",
    "FixtureSpec",
    "GraspSpec",
    "ObjectSpec",
    "Region",
    "SafetySpec",
    "StepVerdict",
    "SuccessSpec",
    "TableSpec",
    "TaskMonitor",
    "TaskSpec",
    "axis_cos",
    "catalog",
    "corner_episodes",
    "draw_episode",
    "env_stream",
    "episode_at",
    "layout_arrays",
    "load_task",
    "load_task_file",
    "support_top",
    "task_from_dict",
]
