"""Cross-simulator comparison: the source's thresholds are used unchanged in every simulator."""

from __future__ import annotations

import json
import sys
from collections.abc import Iterator

import pytest

from safechem_core.datasets import file_sha256
from safechem_core.hookspecs import hookimpl
from safechem_core.pipeline.compare import run_compare
from safechem_core.toy import ToyTaskConfig

pytestmark = pytest.mark.slow  # each test compares a toy run with its twin (every twin cell runs)


@hookimpl
def safechem_register(register) -> None:  # type: ignore[no-untyped-def]
    # a second "engine" with the toy's dynamics: the comparison must show no difference
    register(
        kind="simulator",
        name="toy-twin",
        factory="safechem_core.testing.doubles:ToyTaskEnv",
        config=ToyTaskConfig,
    )


@pytest.fixture
def twin(host) -> Iterator[None]:
    """ "toy-twin" registered for the test."""
    host.register_plugin(sys.modules[__name__], name="twin-test")
    try:
        yield
    finally:
        host.unregister_plugin("twin-test")


@pytest.mark.usefixtures("twin")
def test_compare_uses_the_source_thresholds_everywhere(evaluated) -> None:
    run, cfg = evaluated  # the source's own cells are the evaluation's (the test below)
    rep = run_compare(run, cfg, "toy", ["toy-twin"])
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


@pytest.mark.usefixtures("twin")
def test_compare_reuses_the_evaluations_cells(evaluated) -> None:
    run, cfg = evaluated
    cells = {p.name: p.read_bytes() for p in (run.evaluation / "cells").glob("*.json")}
    run_compare(run, cfg, "toy", ["toy-twin"])
    toy = {p.name: p.read_bytes() for p in (run.compare / "cells").glob("toy__*.json")}
    # the source's cells are the evaluation's, not rerun (a rerun records its own wall_s)
    assert toy and toy == {k: cells[k] for k in toy}
    assert len(list((run.compare / "cells").glob("toy-twin__*.json"))) == len(toy)
