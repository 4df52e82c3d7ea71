"""A third-party switcher with its own grid setting, run through the pipeline by config."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from typing import ClassVar

import numpy as np
import pytest
from pydantic import Field

from safechem_core.hookspecs import hookimpl
from safechem_core.interfaces import SwitchDecision, Switcher
from safechem_core.pipeline.config import PipelineConfig
from safechem_core.pipeline.evaluate import run_sweep
from safechem_core.pipeline.run_dir import RunDir
from safechem_core.pipeline.stages import stage_calibrate, stage_rollouts, thresholds_of
from safechem_core.schemas import StrictModel


class AtOnceConfig(StrictModel):
    n_over: int = Field(2, ge=1, description="components over θ at the same step that switch")
    latch: bool = True


class AtOnce(Switcher):
    """Switches when at least `n_over` components are over θ at the same step."""

    grid_settings: ClassVar[tuple[str, ...]] = ("n_over",)

    def __init__(self, config: AtOnceConfig) -> None:
        self.config = config
        self.latch = config.latch
        self._on = np.zeros(0, dtype=bool)

    def reset(self, n_envs: int | None = None, mask: np.ndarray | None = None) -> None:
        if mask is None:
            self._on = np.zeros(int(n_envs or self._on.size), dtype=bool)
        else:
            self._on[np.asarray(mask, bool)] = False

    def update(self, sigma2: np.ndarray, theta: np.ndarray) -> SwitchDecision:
        over = ~(np.asarray(sigma2) < theta)
        score = over.sum(axis=1) / self.config.n_over
        self._on |= score >= 1
        return SwitchDecision(
            flagged=over, counts=over.astype(np.int64), switch=self._on.copy(), score=score
        )


@hookimpl
def safechem_register(register) -> None:  # type: ignore[no-untyped-def]
    register(kind="switcher", name="at-once", factory=AtOnce, config=AtOnceConfig)


@pytest.fixture
def at_once(host) -> Iterator[None]:
    host.register_plugin(sys.modules[__name__], name="at-once-test")
    try:
        yield
    finally:
        host.unregister_plugin("at-once-test")


@pytest.mark.slow
@pytest.mark.usefixtures("at_once")
def test_the_grid_searches_exactly_the_settings_a_switcher_declares(tmp_path) -> None:
    cfg = PipelineConfig.model_validate(
        {
            "switcher": {"name": "at-once", "config": {"latch": True}},
            "grid": {"values": {"n_over": [1, 3, 5]}, "min_components": 3},
            "rollouts": {"n_episodes": 40, "n_envs": 10},
            "evaluation": {"sizes": [4], "quantiles": ["none", 0.9], "n_groups": 1,
                           "episodes_per_group": 10, "n_envs": 10, "n_traces": 0},
        }
    )  # fmt: skip
    run = RunDir(tmp_path / "run")
    run.write_config(cfg)
    stage_rollouts(run, cfg)
    (rep,) = stage_calibrate(run, cfg)
    assert [c.settings for c in rep.grid] == [{"n_over": 1}, {"n_over": 3}, {"n_over": 5}]
    assert rep.switcher == "at-once" and set(rep.settings) == {"n_over"}
    assert rep.window is None and rep.n_peaks is None  # peak-window's settings do not apply
    report = run_sweep(cfg, thresholds_of(run, cfg), tmp_path / "ev", figures=False)
    assert report.complete, report.missing_cells
    hybrid = [r for r in report.rows if r.mode == "hybrid"]
    assert hybrid and hybrid[0].intervention_rate.mean is not None
    shipped = [m for m in report.detection if m.detector.startswith("at-once")]
    assert shipped and shipped[0].settings == rep.settings


def test_an_undeclared_grid_value_is_a_clear_error(tmp_path, host) -> None:
    from safechem_core.errors import ConfigError
    from safechem_core.pipeline.grid import grid_values

    host.register_plugin(sys.modules[__name__], name="at-once-test")
    try:
        cfg = PipelineConfig.model_validate({"switcher": "at-once"})
        with pytest.raises(ConfigError, match=r"grid\.values\.n_over"):
            grid_values(cfg, ("n_over",))
    finally:
        host.unregister_plugin("at-once-test")
