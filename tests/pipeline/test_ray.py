"""Ray and local executors give identical reports (local Ray, slow)."""

from __future__ import annotations

import pytest

from safechem_core.pipeline.run_dir import RunDir
from safechem_core.pipeline.stages import stage_rollouts, thresholds_of


@pytest.mark.slow
def test_ray_and_local_reports_are_identical(tmp_path, calibrated, small_config) -> None:
    ray = pytest.importorskip("ray")  # here, not at collection: every worker collects this file
    run, cfg = calibrated  # small_config's rollouts and thresholds, made by the local executor
    from safechem_core.pipeline.evaluate import run_sweep

    th = thresholds_of(run, cfg)
    local = run_sweep(cfg, th, tmp_path / "local", figures=False)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        rcfg = small_config(kind="ray")
        remote = run_sweep(rcfg, th, tmp_path / "ray", figures=False)
        # rollout shards on Ray too: the same file content
        rrun = RunDir(tmp_path / "rrun")
        rrun.write_config(rcfg)
        stage_rollouts(
            rrun,
            rcfg.model_copy(update={"rollouts": rcfg.rollouts.model_copy(update={"shards": 3})}),
        )
    finally:
        ray.shutdown()
    assert local.complete and remote.complete
    assert (tmp_path / "local" / "report.json").read_bytes() == (
        tmp_path / "ray" / "report.json"
    ).read_bytes()
    from safechem_core.pipeline.rollouts import load_rollouts

    a = load_rollouts(run.rollouts("toy", "toy", 4))
    b = load_rollouts(rrun.rollouts("toy", "toy", 4))
    assert a.seed.tolist() == b.seed.tolist() and a.success.tolist() == b.success.tolist()
    for x, y in zip(a.sigma2, b.sigma2):
        assert (x == y).all()
