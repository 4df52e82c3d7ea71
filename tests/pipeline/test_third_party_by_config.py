"""A third-party calibrator and switcher, named in a --config file, through the whole pipeline.

`rollouts -> calibrate --grid -> evaluate -> report` by the CLI on the toy doubles, with a
plugin registered on the test host the way an installed one is found (entry points off). The
calibrator records how the pipeline called it: exactly as `ThresholdCalibrator` says.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Iterator, Sequence
from typing import Any, ClassVar

import numpy as np
import pytest
from pydantic import Field

from safechem_core.calibration import as_components, positive_samples
from safechem_core.cli import main
from safechem_core.errors import ConfigError
from safechem_core.hookspecs import RegisterFn, hookimpl
from safechem_core.interfaces import SwitchDecision, Switcher, ThresholdCalibrator
from safechem_core.schemas import StrictModel, Thresholds

pytestmark = pytest.mark.slow  # runs the pipeline with third-party components


class PooledQuantileConfig(StrictModel):
    scale: float = Field(1.0, ge=1.0, description="theta = scale x the empirical quantile")


class PooledQuantile(ThresholdCalibrator):
    """theta[q, i] = scale x the inverted-CDF q-quantile of component i's positive sigma2."""

    calls: ClassVar[list[dict[str, Any]]] = []

    def __init__(self, config: PooledQuantileConfig) -> None:
        self.config = config

    def calibrate(
        self,
        samples: Any,
        quantiles: tuple[float, ...] = (0.9, 0.95, 0.99),
        estimator_key: str | None = None,
        *,
        components: Sequence[int] | None = None,
        episodes: Sequence[np.ndarray] | None = None,
    ) -> Thresholds:
        PooledQuantile.calls.append(
            {"components": components, "episodes": episodes, "hash": estimator_key}
        )
        pos = [positive_samples(c, f"component {i}") for i, c in enumerate(as_components(samples))]
        theta = [[self.config.scale * float(np.quantile(p, q, method="inverted_cdf")) for p in pos]
                 for q in quantiles]  # fmt: skip
        return Thresholds(
            quantiles=list(quantiles),
            components=list(components if components is not None else range(len(pos))),
            theta=theta,
            n_samples=[p.size for p in pos],
            calibrator="pooled-quantile",
            method="inverted_cdf",
            estimator_key=estimator_key,
        )


class StreakConfig(StrictModel):
    streak: int = Field(2, ge=1, description="crossings in a row that flag a component")
    min_components: int = Field(3, ge=1)
    latch: bool = True


class Streak(Switcher):
    """Flags a component after `streak` crossings in a row; switches on `min_components` flags."""

    grid_settings: ClassVar[tuple[str, ...]] = ("streak",)

    def __init__(self, config: StreakConfig) -> None:
        self.config = config
        self.latch = config.latch
        self._run: np.ndarray | None = None
        self._on = np.zeros(0, dtype=bool)

    def reset(self, n_envs: int | None = None, mask: np.ndarray | None = None) -> None:
        if mask is None:
            self._on = np.zeros(int(n_envs or self._on.size), dtype=bool)
            self._run = None
        else:
            self._on[mask] = False
            if self._run is not None:
                self._run[mask] = 0

    def update(self, sigma2: np.ndarray, theta: np.ndarray) -> SwitchDecision:
        s = np.asarray(sigma2, dtype=float)
        if s.shape != (self._on.size, np.size(theta)):
            raise ConfigError(f"sigma2 {s.shape} vs {self._on.size} envs, theta {np.shape(theta)}")
        over = ~(s < theta)
        self._run = np.where(over, (0 if self._run is None else self._run) + 1, 0)
        flagged = self._run >= self.config.streak
        score = flagged.sum(axis=1) / self.config.min_components
        self._on = (self._on & self.latch) | (score >= 1)
        return SwitchDecision(flagged, self._run.copy(), self._on.copy(), score)


@hookimpl
def safechem_register(register: RegisterFn) -> None:
    cal_config = PooledQuantileConfig
    register(kind="calibrator", name="pooled-quantile", factory=PooledQuantile, config=cal_config)
    register(kind="switcher", name="streak", factory=Streak, config=StreakConfig)


@pytest.fixture
def third_party(host) -> Iterator[None]:
    host.register_plugin(sys.modules[__name__], name="third-party-test")
    PooledQuantile.calls.clear()
    try:
        yield
    finally:
        host.unregister_plugin("third-party-test")


CONFIG = {
    "calibrator": {"name": "pooled-quantile", "config": {"scale": 1.0}},
    "switcher": {"name": "streak", "config": {"min_components": 3}},
    "grid": {"values": {"streak": [1, 3, 6]}},
    "components": [0, 1, 2, 3, 4, 5, 6],
    "rollouts": {"n_episodes": 30, "n_envs": 10},
    "evaluation": {"sizes": [5], "quantiles": ["none", 0.9], "n_groups": 1,
                   "episodes_per_group": 10, "n_envs": 10, "n_traces": 0},
}  # fmt: skip


@pytest.mark.usefixtures("third_party")
def test_a_third_party_calibrator_and_switcher_run_the_pipeline_by_config(tmp_path) -> None:
    conf, run = tmp_path / "pipeline.json", tmp_path / "run"
    conf.write_text(json.dumps(CONFIG))
    assert main(["rollouts", "--out", str(run), "--config", str(conf), "--no-progress"]) == 0
    assert main(["calibrate", str(run), "--grid"]) == 0
    assert main(["evaluate", str(run), "--no-progress"]) == 0
    assert main(["report", str(run)]) == 0

    (call,) = PooledQuantile.calls  # one calibrated size, called as the interface says
    assert list(call["components"]) == CONFIG["components"] and call["hash"]
    assert call["episodes"] and all(e.shape[1] == 7 for e in call["episodes"])
    cal_dir = run / "calibration" / "toy" / "toy" / "m5"
    th = json.loads((cal_dir / "thresholds.json").read_text())
    assert th["calibrator"] == "pooled-quantile" and th["bandwidths"] is None
    cal = json.loads((cal_dir / "calibration.json").read_text())
    assert cal["switcher"] == "streak"
    assert [c["settings"] for c in cal["grid"]] == [{"streak": k} for k in (1, 3, 6)]
    report = json.loads((run / "evaluation" / "report.json").read_text())
    assert report["complete"]
    (hybrid,) = [r for r in report["rows"] if r["mode"] == "hybrid"]
    alone = next(r for r in report["rows"] if r["mode"] == "ensemble")
    assert hybrid["intervention_rate"]["mean"] > 0.0  # the streak switcher handed over
    assert hybrid["violation_rate"]["mean"] <= alone["violation_rate"]["mean"]
    shipped = [d for d in report["detection"] if d["detector"].startswith("streak")]
    assert shipped and shipped[0]["settings"] == cal["settings"]
    assert "streak" in (run / "report.html").read_text()
