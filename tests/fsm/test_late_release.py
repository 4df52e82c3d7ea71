"""DART for the gripper: the demonstrator's late release (`FsmDemoConfig.release_lag_steps`).

The recorded label opens when the expert decides to; the executed command stays closed for
the episode's drawn lag, so demos show the closed hand at the release pose labelled open.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("casadi")

from safechem_core.demos import collect_episodes
from safechem_core.layout import GRIPPER

pytestmark = pytest.mark.sim  # needs a physics engine: outside the `-m "not sim"` lane

HALF_OPEN = 0.06  # m: between the closed command (object diameter - squeeze) and open (0.08)


def _closed_hand_open_label(ep) -> int:  # type: ignore[no-untyped-def]
    """Steps after the grasp whose label is 'open' while the fingers are still closed."""
    label = ep.actions[:, 7]
    width = ep.obs[:, GRIPPER].sum(axis=1)
    grasped = int(np.argmax(label < HALF_OPEN))
    after = np.arange(label.shape[0]) > grasped
    return int((after & (label > HALF_OPEN) & (width < HALF_OPEN)).sum())


def _episodes(task: str, lag: int, n: int = 6):  # type: ignore[no-untyped-def]
    eps, _ = collect_episodes(
        "mujoco", task, n, seed=5, n_envs=n, policy_config={"release_lag_steps": lag}
    )
    return eps


def test_late_release_records_the_closed_hand_with_the_open_label() -> None:
    on = [_closed_hand_open_label(ep) for ep in _episodes("pick_place", 10)]
    off = [_closed_hand_open_label(ep) for ep in _episodes("pick_place", 0)]
    # on time, the fingers open at the first open label: at most that one step
    assert max(off) <= 1, off
    # late, the lag (uniform 0..10) adds steps; 6 episodes all drawing 0 is (1/11)^6
    assert sum(on) > sum(off) and max(on) >= 3, (on, off)
    assert max(on) <= 11, on


def test_lift_demos_do_not_depend_on_the_release_lag() -> None:
    a, b = _episodes("lift", 0, n=4), _episodes("lift", 10, n=4)
    assert [e.episode for e in a] == [e.episode for e in b]
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.actions, y.actions)
