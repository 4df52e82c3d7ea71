"""The calibration grid for any switcher: the settings it declares, replayed on the rollouts.

A switcher declares which of its config fields the grid may search (`Switcher.grid_settings`;
peak-window: window and n_peaks). Their values come from `GridSettings` (``windows`` and
``n_peaks`` for those two, ``values[name]`` for any other); a switcher that declares none is
scored once with its config as given. Each cell's switcher is replayed over the calibration
episodes exactly as the Shield would run it (`detection.replay`), trajectory-level: a positive
is a failed episode, "detected" means the switch fires at some step of it.
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import CalibrationError, ConfigError
from .components import make_switcher
from .config import GridCell, PipelineConfig
from .rollouts import RolloutSet
from .traces import TestTraces


def grid_values(cfg: PipelineConfig, declared: tuple[str, ...]) -> dict[str, list[Any]]:
    """The values the grid tries for each declared setting."""
    g = cfg.grid
    out: dict[str, list[Any]] = {}
    for name in declared:
        if name in g.values:
            out[name] = list(g.values[name])
        elif name == "window":
            out[name] = list(g.windows)
        elif name == "n_peaks":
            out[name] = list(g.n_peaks)
        else:
            raise ConfigError(
                f"switcher {cfg.switcher.name!r} declares the grid setting {name!r} but "
                f"grid.values has no {name!r}. Fix: set grid.values.{name} to a list of values."
            )
    return out


def as_traces(rollouts: RolloutSet, obs: list[np.ndarray] | None) -> TestTraces:
    """The rollouts in the replay's shape (obs only where a switcher needs them)."""
    n = len(rollouts.sigma2)
    return TestTraces(
        seed=np.asarray(rollouts.seed),
        success=np.asarray(rollouts.success, dtype=bool),
        violation=np.array([k is not None for k in rollouts.violation_kind], dtype=bool),
        length=np.asarray(rollouts.length, dtype=np.int64),
        sigma2=list(rollouts.sigma2),
        obs=obs if obs is not None else [np.zeros((int(t), 29)) for t in rollouts.length[:n]],
    )


def cell_of(first: np.ndarray, rollouts: RolloutSet, settings: dict[str, Any]) -> GridCell:
    """Detection rate, false alarms, F1 and lead times of one cell's first firings."""
    failed = ~np.asarray(rollouts.success, dtype=bool)
    violation = np.array([k is not None for k in rollouts.violation_kind], dtype=bool)
    event = np.asarray(rollouts.length) - 1
    fired = first >= 0
    tp, fp = int(np.sum(fired & failed)), int(np.sum(fired & ~failed))
    fn = int(np.sum(~fired & failed))
    n_pos, n_neg = int(failed.sum()), int((~failed).sum())
    hit = fired & failed
    lead, lead_v = (event - first)[hit], (event - first)[hit & violation]
    return GridCell(
        window=settings.get("window"),
        n_peaks=settings.get("n_peaks"),
        settings=dict(settings),
        detection_rate=tp / n_pos if n_pos else 0.0,
        false_alarm_rate=fp / n_neg if n_neg else 0.0,
        f1=2 * tp / (2 * tp + fp + fn) if (2 * tp + fp + fn) else 0.0,
        true_positives=tp,
        false_positives=fp,
        false_negatives=fn,
        lead_time_steps=float(lead.mean()) if lead.size else None,
        lead_time_violation_steps=float(lead_v.mean()) if lead_v.size else None,
        pre_emptive_fraction=float(np.mean(lead > 0)) if lead.size else None,
    )


def switcher_grid(
    cfg: PipelineConfig,
    rollouts: RolloutSet,
    theta: np.ndarray,
    components: list[int],
    obs: list[np.ndarray] | None = None,
) -> list[GridCell]:
    """Every valid cell of the switcher's declared grid, scored on `rollouts`."""
    from .detection import replay

    probe = make_switcher(cfg)
    if probe.needs_obs and obs is None:
        raise CalibrationError(
            f"switcher {cfg.switcher.name!r} reads the observation, which these calibration "
            "episodes do not have (demonstrations stand in for rollouts). Fix: calibrate on "
            "rollouts with successes (nominal.source 'rollouts')."
        )
    values = grid_values(cfg, type(probe).grid_settings)
    traces = as_traces(rollouts, obs)
    cells = []
    for combo in itertools.product(*values.values()):
        settings = dict(zip(values.keys(), combo))
        try:
            sw = make_switcher(cfg, settings)
        except ConfigError:
            continue  # e.g. n_peaks > window + 1: a cell that can never fire
        _, first = replay(sw, traces, theta, components)
        cells.append(cell_of(first, rollouts, settings))
    if not cells:
        raise CalibrationError(
            f"the grid {values} of switcher {cfg.switcher.name!r} has no valid cell. Fix: widen "
            "the grid (e.g. windows, or lower n_peaks)."
        )
    return cells


def chosen_settings(th_path: Path | None) -> dict[str, Any] | None:
    """The grid's chosen switcher settings, from the calibration report beside the thresholds
    (None when there is none: the thresholds' window / n_peaks are used)."""
    if th_path is None:
        return None
    cal = th_path.parent / "calibration.json"
    if not cal.exists():
        return None
    data = json.loads(cal.read_text(encoding="utf-8"))
    if "settings" not in data or (not data["settings"] and data.get("window") is not None):
        return None  # written before the grid recorded its settings: window / n_peaks
    return dict(data["settings"])
