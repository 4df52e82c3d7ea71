"""The demo on the real components (MuJoCo lift, BC-RNN ensemble, FSM backup), tiny counts."""

from __future__ import annotations

import json

import pytest

from safechem_core.cli import main
from safechem_core.plugins import available

pytest.importorskip("torch")
pytest.importorskip("mujoco")
pytest.importorskip("casadi")

pytestmark = pytest.mark.sim  # needs a physics engine: outside the `-m "not sim"` lane


@pytest.mark.slow
def test_demo_runs_end_to_end_on_the_real_components(tmp_path) -> None:
    if "mujoco" not in available("simulator") or "fsm" not in available("backup"):
        pytest.skip("the mujoco simulator or the fsm backup is not registered")
    run = tmp_path / "run"
    argv = [
        "demo",
        "--out",
        str(run),
        "--demos",
        "6",
        "--members",
        "2",
        "--epochs",
        "1",
        "--rollouts",
        "4",
        "--sizes",
        "1,2",
        "--quantiles",
        "none,0.9",
        "--groups",
        "1",
        "--episodes",
        "2",
        "--n-envs",
        "2",
        "--max-steps",
        "60",
        "--precision",
        "bfloat16",  # the fast path end to end (float32 runs in the pipeline's other tests)
        "--no-progress",
    ]
    assert main(argv) == 0
    rep = json.loads((run / "evaluation" / "report.json").read_text())
    modes = {(r["mode"], r["size"]) for r in rep["rows"]}
    assert {("ensemble", 1), ("ensemble", 2), ("backup", None)} <= modes
    # the hybrid row ran, or is listed as not calibrated: never silently absent
    assert ("hybrid", 2) in modes or rep["uncalibrated"] == ["mujoco/lift M=2 θ0.9"]
    assert rep["complete"] and (run / "report.html").is_file()
    if ("hybrid", 2) in modes:  # the thresholds are bound to the precision they were made in
        thr = json.loads((run / "calibration/mujoco/lift/m2/thresholds.json").read_text())
        assert thr["estimator_key"].endswith("+bfloat16+hidden_reset=never")
    man = json.loads((run / "manifest.json").read_text())
    assert "train:lift" in man["stages"] and man["inputs"]  # the checkpoint's sha256
