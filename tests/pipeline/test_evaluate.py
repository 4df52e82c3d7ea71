"""The sweep: reproducible, resumable, honest about cells that have no result."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from pydantic import Field

from safechem_core.hookspecs import hookimpl
from safechem_core.pipeline.config import PipelineConfig
from safechem_core.pipeline.evaluate import cell_specs, run_sweep
from safechem_core.pipeline.run_dir import RunDir
from safechem_core.pipeline.stages import stage_calibrate, stage_rollouts, thresholds_of
from safechem_core.pipeline.toy import RiskyToyConfig, RiskyToyEstimator
from tests.pipeline.pipeline_helpers import small_pipeline_config
from tests.run_helpers import builtins_host, copy_run


@pytest.fixture(scope="module")
def two_sweeps(calibrated_once: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple:
    """`small_config`'s sweep run twice over its calibrated run, into a/ and b/ (read-only)."""
    tmp = tmp_path_factory.mktemp("sweeps")
    run, cfg = RunDir(copy_run(calibrated_once, tmp / "run")), small_pipeline_config()
    with builtins_host():
        th = thresholds_of(run, cfg)
        a = run_sweep(cfg, th, tmp / "a", figures=False)
        b = run_sweep(cfg, th, tmp / "b", figures=False)
    return run, cfg, th, (a, tmp / "a"), (b, tmp / "b")


@pytest.mark.slow
def test_sweep_is_reproducible_and_the_hybrid_beats_the_ensemble(two_sweeps: tuple) -> None:
    _, _, _, (a, a_dir), (b, b_dir) = two_sweeps
    assert b == a
    assert a.complete and not a.missing_cells
    assert (a_dir / "report.json").read_bytes() == (b_dir / "report.json").read_bytes()
    for name in ("success", "violations", "details"):
        assert (a_dir / "tables" / f"{name}.md").read_text() == (
            b_dir / "tables" / f"{name}.md"
        ).read_text()
    rows = {(r.mode, r.size, r.quantile): r for r in a.rows}
    assert ("backup", None, None) in rows and ("hybrid", 1, 0.9) not in rows
    alone = rows[("ensemble", 4, "none")]
    assert alone.violation_rate.mean > 0  # the toy ensemble does drop things
    for q in (0.9, 0.99):
        hyb = rows[("hybrid", 4, q)]
        assert hyb.success_rate.mean >= alone.success_rate.mean
        assert hyb.violation_rate.mean <= alone.violation_rate.mean
        assert hyb.intervention_rate.mean > 0 and hyb.mean_switch_step.mean > 0
    assert rows[("ensemble", 4, "none")].intervention_rate.mean == 0


@pytest.mark.slow
def test_rerun_skips_current_cells_and_reruns_changed_ones(two_sweeps: tuple, tmp_path) -> None:
    _, cfg, th, (_, a_dir), _ = two_sweeps
    out = copy_run(a_dir, tmp_path / "ev")  # a finished sweep, this test's own copy
    cells = sorted((out / "cells").glob("*.json"))
    before = {p.name: p.stat().st_mtime_ns for p in cells}
    run_sweep(cfg, th, out, figures=False)
    assert {p.name: p.stat().st_mtime_ns for p in cells} == before  # nothing rerun
    more = cfg.model_copy(
        update={"evaluation": cfg.evaluation.model_copy(update={"episodes_per_group": 9})}
    )
    rep = run_sweep(more, th, out, figures=False)
    assert all(p.stat().st_mtime_ns != before[p.name] for p in cells)  # all rerun
    assert rep.rows[0].episodes == 18


class CrashConfig(RiskyToyConfig):
    marker: str = Field(description="crash (os._exit) once, when this file does not exist")


class CrashOnce(RiskyToyEstimator):
    def __init__(self, cfg: CrashConfig) -> None:
        super().__init__(RiskyToyConfig(**cfg.model_dump(exclude={"marker"})))
        self.marker = Path(cfg.marker)

    def predict(self, obs: np.ndarray):  # type: ignore[no-untyped-def]
        if not self.marker.exists():
            self.marker.write_text("crashed")
            os._exit(1)  # the worker process dies mid-cell
        return super().predict(obs)


@hookimpl
def safechem_register(register) -> None:  # type: ignore[no-untyped-def]
    register(kind="estimator", name="crash-once", factory=CrashOnce, config=CrashConfig)


@pytest.mark.parametrize("retries", [1, 0])
def test_a_killed_worker_is_resumed_or_reported(host, tmp_path, retries, small_config) -> None:
    import sys

    host.register_plugin(sys.modules[__name__], name="crash-test")
    try:
        cfg = PipelineConfig.model_validate(
            {
                **small_config().model_dump(mode="json"),
                "estimator": {"name": "crash-once", "config": {"marker": str(tmp_path / "m")}},
                "evaluation": {
                    "sizes": [2],
                    "quantiles": ["none"],
                    "n_groups": 3,
                    "episodes_per_group": 3,
                    "n_envs": 2,
                    "backup_only": False,
                },
                "executor": {"workers": 2, "start_method": "fork", "retries": retries},
            }
        )
        rep = run_sweep(cfg, {}, tmp_path / "ev", figures=False)
        expected = [s["cell_id"] for s in cell_specs(cfg, {})]
        assert len(expected) == 3
        if retries:
            assert rep.complete and rep.rows[0].groups == 3
        else:
            assert not rep.complete and rep.missing_cells  # listed, not silently dropped
            assert set(rep.missing_cells) <= set(expected)
            assert rep.rows[0].missing_groups
            text = (tmp_path / "ev" / "tables" / "success.md").read_text()
            assert "missing groups" in text
            assert (tmp_path / "ev" / "tables" / "MISSING.md").exists()
            # a rerun resumes: only the missing cells run, then the table is whole
            rep2 = run_sweep(cfg, {}, tmp_path / "ev", figures=False)
            assert rep2.complete and rep2.rows[0].groups == 3
    finally:
        host.unregister_plugin("crash-test")


@pytest.mark.slow
def test_sizes_without_thresholds_are_reported_not_dropped(tmp_path, host, small_config) -> None:
    from safechem_core.cli.calibrate_cmd import calibrate_cli
    from safechem_core.pipeline.stages import stage_evaluate

    data = small_config().model_dump(mode="json")
    data["estimator"] = {"name": "toy-risky", "config": {"risk": 1.0}}  # every episode drops
    cfg = PipelineConfig.model_validate(data)
    run = RunDir(tmp_path / "run")
    run.write_config(cfg)
    stage_rollouts(run, cfg)
    assert stage_calibrate(run, cfg) == []  # nothing to calibrate on: no success
    assert (run.calibration("toy", "toy", 4) / "calibration_error.txt").exists()
    said: list[str] = []
    assert calibrate_cli(str(run.root), "unused", said.append) == 3  # not a silent success
    assert "could not be calibrated" in said[-1]
    rep = stage_evaluate(run, cfg)
    assert rep.uncalibrated == ["toy/toy M=4 θ0.9", "toy/toy M=4 θ0.99", "toy/toy M=4 progress"]
    assert not any(r.mode == "hybrid" for r in rep.rows)
    success = (run.evaluation / "tables" / "success.md").read_text()
    assert "n/c" in success
    assert (run.evaluation / "tables" / "UNCALIBRATED.md").exists()
