"""Calibration on teacher-forced demonstrations when the rollouts hold too few successes."""

from __future__ import annotations

import numpy as np
import pytest

from safechem_core.calibration import kde_thresholds
from safechem_core.datasets import file_sha256
from safechem_core.demos import collect_demos
from safechem_core.errors import CalibrationError
from safechem_core.pipeline.calibrate import calibrate_rollouts, demo_variances
from safechem_core.pipeline.components import make_estimator
from safechem_core.pipeline.config import PipelineConfig
from safechem_core.pipeline.rollouts import load_rollouts
from safechem_core.pipeline.run_dir import RunDir
from safechem_core.pipeline.stages import stage_calibrate, stage_evaluate, stage_rollouts


def _always_failing(small_config, **nominal) -> PipelineConfig:
    data = small_config().model_dump(mode="json")
    data["estimator"] = {"name": "toy-risky", "config": {"risk": 1.0}}  # every episode drops
    data["nominal"] = nominal
    return PipelineConfig.model_validate(data)


@pytest.mark.slow
@pytest.mark.usefixtures("host")
def test_auto_falls_back_to_the_demos_and_the_hybrid_runs(tmp_path, small_config) -> None:
    run = RunDir(tmp_path / "run")
    collect_demos("toy", "toy", 12, run.root / "demos" / "toy.hdf5", seed=3, n_envs=4,
                  policy="toy", progress=False)  # fmt: skip
    cfg = _always_failing(small_config, source="auto", demos="demos/{task}.hdf5", max_demos=10)
    run.write_config(cfg)
    stage_rollouts(run, cfg)
    ro = load_rollouts(run.rollouts("toy", "toy", 4))
    assert not ro.success.any()

    (rep,) = stage_calibrate(run, cfg)
    assert rep.nominal_source == "demos" and rep.n_nominal_demos == 10
    assert rep.nominal_demos == "demos/toy.hdf5"
    assert rep.nominal_demos_sha256 == file_sha256(run.root / "demos" / "toy.hdf5")
    # the thresholds are the KDE quantiles of the demos' teacher-forced variances
    traces, names = demo_variances(make_estimator(cfg, "toy", "toy", 4), run.root / "demos" /
                                   "toy.hdf5", 10)  # fmt: skip
    assert len(names) == 10 and all(t.shape[0] > 10 for t in traces)
    th = run.calibration("toy", "toy", 4) / "thresholds.json"
    from safechem_core.schemas import Thresholds

    got = Thresholds.load(th)
    cols = [np.concatenate([t[:, c] for t in traces]) for c in cfg.components]
    want = kde_thresholds([c[c > 0] for c in cols], tuple(cfg.quantiles))
    np.testing.assert_allclose(np.asarray(got.theta), np.asarray(want), rtol=1e-9)
    assert got.estimator_key == ro.estimator_key
    # the grid counts the demos as the negatives: false alarms are out of 10
    for cell in rep.grid:
        assert cell.false_positives <= 10
        assert cell.true_positives + cell.false_negatives == len(ro.success)

    report = stage_evaluate(run, cfg)
    assert not report.uncalibrated
    assert any(r.mode == "hybrid" for r in report.rows)


@pytest.mark.usefixtures("host")
def test_rollouts_only_refuses_and_names_the_fallback(tmp_path, small_config) -> None:
    cfg = _always_failing(small_config)  # nominal.source defaults to the paper's 'rollouts'
    run = RunDir(tmp_path / "run")
    run.write_config(cfg)
    stage_rollouts(run, cfg)
    with pytest.raises(CalibrationError, match=r"nominal\.source 'auto' or 'demos'"):
        calibrate_rollouts(cfg, run.rollouts("toy", "toy", 4), tmp_path / "out")


@pytest.mark.usefixtures("host")
def test_a_missing_demos_file_is_a_clear_error(tmp_path, small_config) -> None:
    cfg = _always_failing(small_config, source="auto", demos="nowhere/{task}.hdf5")
    run = RunDir(tmp_path / "run")
    run.write_config(cfg)
    stage_rollouts(run, cfg)
    with pytest.raises(CalibrationError, match=r"nowhere/toy\.hdf5 \(nominal.demos\) does not"):
        calibrate_rollouts(cfg, run.rollouts("toy", "toy", 4), tmp_path / "out", run.root)


def test_demos_source_needs_a_file() -> None:
    with pytest.raises(ValueError, match=r"nominal\.demos"):
        PipelineConfig.model_validate({"nominal": {"source": "demos"}})
