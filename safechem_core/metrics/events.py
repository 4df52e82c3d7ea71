"""When an episode failed, how early a detector saw it, and how often it cried wolf.

The failure event of a failed episode is:

* a safety violation: the step it happened (the episode ends there, so its last step);
* a timeout (neither success nor violation): the last step with task progress
  (`safechem_core.progress`: the observation's task potential fell by `min_progress_m` below
  its record), i.e. the moment it stalled for good. Without the potential, the last step.

Lead time = event step - first firing step: positive when the detector fired before the event
(pre-emptive), zero or negative when it fired at or after it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..errors import ConfigError
from ..layout import CONTROL_DT_S
from ..progress import DEFAULT_MIN_PROGRESS_M, last_progress_step


@dataclass(frozen=True)
class FailureEvents:
    """Per episode: `failed` `(E,)` bool, `event_step` `(E,)` int (-1 for successes) and
    `kind` (None, ``"violation"`` or ``"timeout"``)."""

    failed: np.ndarray
    event_step: np.ndarray
    kind: list[str | None]


def failure_events(
    success: ArrayLike,
    violation: ArrayLike,
    length: ArrayLike,
    potentials: Sequence[np.ndarray] | None = None,
    min_progress_m: float = DEFAULT_MIN_PROGRESS_M,
) -> FailureEvents:
    """The failure event of every episode (see the module docstring)."""
    ok = np.asarray(success, dtype=bool)
    bad = np.asarray(violation, dtype=bool)
    n = np.asarray(length, dtype=np.int64)
    if not (ok.shape == bad.shape == n.shape) or ok.ndim != 1:
        raise ConfigError(
            f"success {ok.shape}, violation {bad.shape} and length {n.shape} must be (E,) each"
        )
    if potentials is not None and len(potentials) != ok.size:
        raise ConfigError(f"{len(potentials)} potentials for {ok.size} episodes")
    event = np.full(ok.size, -1, dtype=np.int64)
    kinds: list[str | None] = []
    for e in range(ok.size):
        if ok[e]:
            kinds.append(None)
        elif bad[e] or potentials is None:
            event[e] = n[e] - 1
            kinds.append("violation" if bad[e] else "timeout")
        else:
            event[e] = last_progress_step(potentials[e][: n[e]], min_progress_m)
            kinds.append("timeout")
    return FailureEvents(failed=~ok, event_step=event, kind=kinds)


def lead_times(first_fire: np.ndarray, events: FailureEvents) -> np.ndarray:
    """`event - first firing` (steps) of the failed episodes the detector fired on."""
    f = np.asarray(first_fire, dtype=np.int64)
    hit = events.failed & (f >= 0)
    out: np.ndarray = (events.event_step - f)[hit]
    return out


def false_alarms_per_minute(
    first_fire: np.ndarray,
    success: ArrayLike,
    length: ArrayLike,
    control_dt_s: float = CONTROL_DT_S,
) -> float | None:
    """Firings on successful episodes per minute of successful operation (None: no success).

    A latching switcher fires at most once per episode, so this counts episodes; the minutes
    are those the successful episodes ran.
    """
    ok = np.asarray(success, dtype=bool)
    f = np.asarray(first_fire, dtype=np.int64)
    minutes = float(np.asarray(length, dtype=np.float64)[ok].sum()) * control_dt_s / 60.0
    if minutes <= 0:
        return None
    return float(np.sum((f >= 0) & ok)) / minutes
