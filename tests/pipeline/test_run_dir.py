"""The run directory records what a run used: config, versions, inputs' and artifacts' sha256."""

from __future__ import annotations

import hashlib
import json

from safechem_core.pipeline.config import ComponentRef, PipelineConfig, pipeline_hash
from safechem_core.pipeline.run_dir import RunDir
from safechem_core.pipeline.stages import input_files


def test_manifest_records_config_versions_inputs_and_artifacts(tmp_path) -> None:
    ckpt = tmp_path / "lift.pt"
    ckpt.write_bytes(b"weights")
    cfg = PipelineConfig(
        tasks=["lift"],
        estimator=ComponentRef(
            name="toy-risky", config={"checkpoint": str(tmp_path / "{task}.pt")}
        ),
    )
    assert input_files(cfg) == [ckpt]
    run = RunDir(tmp_path / "run")
    run.write_config(cfg)
    art = tmp_path / "run" / "a.txt"
    art.write_text("x")
    run.record_stage("rollouts", [art], 1.5, inputs=input_files(cfg))
    man = json.loads(run.manifest_path.read_text())
    assert man["config_hash"] == pipeline_hash(cfg)  # the config hashed under its old names
    assert man["versions"]["numpy"] and "ray" in man["versions"]
    assert man["inputs"][str(ckpt)] == hashlib.sha256(b"weights").hexdigest()
    assert man["stages"]["rollouts"]["artifacts"] == {"a.txt": hashlib.sha256(b"x").hexdigest()}
    assert run.config() == cfg  # the resolved config reads back
