"""Cross-simulator comparison: the source's thresholds are used unchanged in every simulator."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import pytest

from safechem_core.datasets import file_sha256
from safechem_core.hookspecs import hookimpl
from safechem_core.pipeline.compare import run_compare
from safechem_core.pipeline.run_dir import RunDir
from safechem_core.toy import ToyTaskConfig
from tests.pipeline.pipeline_helpers import small_pipeline_config
from tests.run_helpers import builtins_host, copy_run

pytestmark = pytest.mark.slow  # a comparison of a toy run with its twin (every twin cell runs)


@hookimpl
def safechem_register(register) -> None:  # type: ignore[no-untyped-def]
    # a second "engine" with the toy's dynamics: the comparison must show no difference
    register(
        kind="simulator",
        name="toy-twin",
        factory="safechem_core.testing.doubles:ToyTaskEnv",
        config=ToyTaskConfig,
    )


@pytest.fixture(scope="module")
def compared(evaluated_once: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Any, ...]:
    """The evaluated toy run compared with "toy-twin" (registered for the comparison): the
    run, its evaluation's cells as they were before, and the report. The tests only read it."""
    run = RunDir(copy_run(evaluated_once, tmp_path_factory.mktemp("compare") / "run"))
    cells = {p.name: p.read_bytes() for p in (run.evaluation / "cells").glob("*.json")}
    with builtins_host() as host:
        host.register_plugin(sys.modules[__name__], name="twin-test")
        rep = run_compare(run, small_pipeline_config(), "toy", ["toy-twin"])
    return run, cells, rep


def test_compare_uses_the_source_thresholds_everywhere(compared: tuple[Any, ...]) -> None:
    run, _, rep = compared
    assert rep.simulators == ["toy", "toy-twin"] and rep.complete
    hybrid = [r for r in rep.rows if r.mode == "hybrid"]
    # ensemble M=1, 4; hybrid and its matched random trigger at θ0.9, 0.99; progress; backup
    modes = sorted(r.mode for r in rep.rows)
    assert len(hybrid) == 2 and modes == sorted(
        ["ensemble"] * 2 + ["hybrid"] * 2 + ["random"] * 2 + ["progress", "backup"]
    )
    for r in rep.rows:
        assert set(r.by_simulator) == {"toy", "toy-twin"}
        assert r.success_diff == 0.0 and r.violation_diff == 0.0
    th = file_sha256(run.thresholds("toy", "toy", 4))
    twin_cells = [
        json.loads(p.read_text())
        for p in (run.compare / "cells").glob("toy-twin__toy__hybrid*.json")
    ]
    assert twin_cells and all(c["thresholds_sha256"] == th for c in twin_cells)
    assert "Δ success" in (run.compare / "comparison.md").read_text()


def test_compare_reuses_the_evaluations_cells(compared: tuple[Any, ...]) -> None:
    run, evaluated, _ = compared
    toy = {p.name: p.read_bytes() for p in (run.compare / "cells").glob("toy__*.json")}
    # the source's cells are the evaluation's, not rerun (a rerun records its own wall_s)
    assert toy and toy == {k: evaluated[k] for k in toy}
    assert len(list((run.compare / "cells").glob("toy-twin__*.json"))) == len(toy)
