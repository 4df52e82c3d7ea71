"""The models whose JSON Schemas are published in spec/schemas/ (scripts/export_schemas.py).

Add a model here as ``"module:ClassName"``; a test regenerates every schema and fails when a
committed file drifts from its model.
"""

from __future__ import annotations

import importlib
import json
from pathlib import Path
from typing import Any

EXPORTED_MODELS: list[str] = [
    "safechem_core.schemas:Thresholds",
    "safechem_core.schemas:Registration",
    "safechem_core.schemas:SimulatorConfig",
    "safechem_core.schemas:SwitcherConfig",
    "safechem_core.schemas:CalibratorConfig",
    "safechem_core.schemas:ProgressSwitcherConfig",
    "safechem_core.schemas:CombinedSwitcherConfig",
    "safechem_core.schemas:ConformalCalibratorConfig",
    "safechem_core.schemas:ShieldConfig",
    "safechem_core.ensemble.config:BcRnnTrainConfig",
    "safechem_core.ensemble.config:BcRnnEnsembleConfig",
    "safechem_core.policies.config:PolicyEnsembleConfig",
    "safechem_core.policies.config:SampledPolicyConfig",
    "safechem_core.bridge.config:BridgeConfig",
    "safechem_core.bridge.config:BridgeCounters",
    "safechem_pybullet.config:PybulletConfig",
    "safechem_core.pipeline.config:PipelineConfig",
    "safechem_core.pipeline.config:CalibrationReport",
    "safechem_core.pipeline.config:CellResult",
    "safechem_core.pipeline.config:EvaluationReport",
    "safechem_core.pipeline.config:ComparisonReport",
    "safechem_core.pipeline.config:RunManifest",
    "safechem_core.tasks.spec:TaskSpec",
    "safechem_core.tasks.episode:Episode",
    "safechem_mujoco.config:MujocoConfig",
    "safechem_fsm.config:FsmConfig",
    "safechem_fsm.config:FsmDemoConfig",
]


def schemas() -> dict[str, dict[str, Any]]:
    """File name (``Thresholds.json``) -> JSON Schema, for every exported model."""
    out: dict[str, dict[str, Any]] = {}
    for ref in EXPORTED_MODELS:
        module, _, attr = ref.partition(":")
        model = getattr(importlib.import_module(module), attr)
        out[f"{attr}.json"] = model.model_json_schema(mode="validation")
    return out


def render(schema: dict[str, Any]) -> str:
    """The exact text written to disk (stable key order, trailing newline)."""
    return json.dumps(schema, indent=2, sort_keys=True) + "\n"


def write_all(directory: str | Path) -> list[Path]:
    """Write every schema into `directory` atomically; return the paths."""
    from .atomic import write_text

    paths = []
    for name, schema in schemas().items():
        path = Path(directory) / name
        write_text(path, render(schema))
        paths.append(path)
    return paths
