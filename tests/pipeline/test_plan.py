"""The pipeline resolves its config once, into a plan (`pipeline/plan.py`) the stages consume
and the run directory records; the hashes by which a rerun recognises its work are unchanged."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import h5py
import pytest

from safechem_core.atomic import write_json
from safechem_core.cli import main
from safechem_core.pipeline import components, evaluate
from safechem_core.pipeline.config import ComponentRef, config_hash
from safechem_core.pipeline.evaluate import cell_specs
from safechem_core.pipeline.names import legacy_names
from safechem_core.pipeline.plan import Plan
from safechem_core.pipeline.rollouts import rollouts_hash
from safechem_core.pipeline.run_dir import RunDir
from safechem_core.pipeline.stages import (
    stage_calibrate,
    stage_evaluate,
    stage_rollouts,
    thresholds_of,
)
from safechem_core.schemas import Thresholds
from tests.run_helpers import builtins_host, copy_run

#: what resolves the config: a stage that calls one of these re-derives what the plan knows
RESOLVERS = ("size_field", "estimator_config", "estimator_spec", "env_spec", "backup_spec")

#: computed by the code before the plan existed (commit 658d903) for `small_config`; a rerun
#: finds its rollouts and cells by these, so a change would recompute every resumed run
PINNED_ROLLOUTS_M4 = "383d3b4b648ebd0d3c2a92dd085aa4067b1ed4f01b8ad219e252533852a357c2"
PINNED_CELLS = {
    "toy__toy__ensemble__m1__none__g0": (
        "47164e2c146b7b7865d428c48d2cc0a128211520faa2d82b8f1661463622457b"
    ),
    "toy__toy__ensemble__m4__none__g1": (
        "67c9b5e7ee00b231afbee6e840ad6bfcd17a50a948e8f4bdced3e7ca3f42419f"
    ),
    "toy__toy__backup__m0__none__g0": (
        "1a55cb79341eb9e69918cc352190d65f6295eece009adffddfb39b492b3ca944"
    ),
}

DEMO_FLAGS = [
    "--rollout-episodes", "30", "--groups", "2", "--episodes", "6", "--n-envs", "4",
    "--quantiles", "none,0.9", "--no-progress",
]  # fmt: skip


def test_the_hashes_are_the_ones_runs_have_recorded(host, small_config) -> None:
    cfg = small_config()
    plan = Plan.from_config(cfg)
    assert plan.size("toy", "toy", 4).rollouts_hash == PINNED_ROLLOUTS_M4
    assert rollouts_hash(cfg, "toy", "toy", 4) == PINNED_ROLLOUTS_M4  # without a plan
    for specs in (cell_specs(cfg, {}, plan=plan), cell_specs(cfg, {})):
        hashes = {s["cell_id"]: s["config_hash"] for s in specs}
        assert {k: hashes[k] for k in PINNED_CELLS} == PINNED_CELLS


def _as_written_before_the_rename(run: RunDir, cfg: Any) -> None:
    """Each thresholds file and rollouts file of the run as versions before ``checkpoint_hash``
    was renamed ``estimator_key`` wrote them: the same record, the key under its old name."""
    for sp in run.plan(cfg).calibrated():
        files = sp.files()
        th = json.loads(files.thresholds.read_text(encoding="utf-8"))
        old = {("checkpoint_hash" if k == "estimator_key" else k): v for k, v in th.items()}
        write_json(files.thresholds, old)  # as `Thresholds.save` writes
        with h5py.File(files.rollouts, "a") as fh:
            fh.attrs["checkpoint_hash"] = fh.attrs["estimator_key"]
            del fh.attrs["estimator_key"]


@pytest.mark.slow  # evaluates a toy run, then resumes it
def test_a_run_made_before_the_key_rename_resumes_with_nothing_recomputed(
    calibrated, monkeypatch
) -> None:
    """Every hybrid cell's config_hash includes its thresholds file's sha256: calibrating a run
    again must keep an unchanged record's bytes, also one that still says checkpoint_hash."""
    run, cfg = calibrated
    _as_written_before_the_rename(run, cfg)
    plan = run.plan(cfg)
    (sp,) = plan.calibrated()
    key = Thresholds.load(sp.files().thresholds).estimator_key
    assert key is not None and key.endswith("+members=4")
    stage_evaluate(run, cfg)  # the old run's cells, keyed by the old files' sha256
    kept = {p: p.read_bytes() for p in (sp.files().thresholds, sp.files().rollouts)}
    specs = cell_specs(cfg, thresholds_of(run, cfg), plan=plan)
    hashes = {s["cell_id"]: s["config_hash"] for s in specs}
    assert any("__hybrid__" in c for c in hashes)

    stage_rollouts(run, cfg)  # resumed: the rollouts are current, calibration runs again
    stage_calibrate(run, cfg)
    assert {p: p.read_bytes() for p in kept} == kept  # not rewritten: the same sha256
    assert Thresholds.load(sp.files().thresholds).estimator_key == key  # and bound as before
    again = cell_specs(cfg, thresholds_of(run, cfg), plan=run.plan(cfg))
    assert {s["cell_id"]: s["config_hash"] for s in again} == hashes

    def no_cell_runs(tasks: list[Any], *args: Any, **kw: Any) -> list[Any]:
        assert tasks == [], f"recomputed: {[t[0] for t in tasks]}"
        return []

    monkeypatch.setattr(evaluate, "run_tasks", no_cell_runs)
    assert stage_evaluate(run, cfg).missing_cells == []
    # a record that did change is written afresh, under the new name
    th = Thresholds.load(sp.files().thresholds)
    th.model_copy(update={"window": 3}).save(sp.files().thresholds)
    stage_calibrate(run, cfg)
    assert '"estimator_key"' in sp.files().thresholds.read_text(encoding="utf-8")


def _old(record: Any) -> Any:
    """`record` (a JSON value) with the quantile keys under their names before the rename."""
    if isinstance(record, list):
        return [_old(x) for x in record]
    if not isinstance(record, dict):
        return record
    names = {"quantile": "threshold"}
    if "n_groups" in record:  # the sweep's settings or report: their list was `thresholds`
        names["quantiles"] = "thresholds"
    return {names.get(k, k): _old(v) for k, v in record.items()}


def _as_written_before_the_quantile_rename(run: RunDir) -> None:
    """The run's config.json, cells and report as versions before ``threshold`` (a quantile)
    was renamed ``quantile`` wrote them: the same records, the keys under their old names."""
    config = json.loads(run.config_path.read_text(encoding="utf-8"))
    write_json(run.config_path, {**config, "evaluation": _old(config["evaluation"])})
    for path in [*(run.evaluation / "cells").glob("*.json"), run.evaluation / "report.json"]:
        if not path.name.endswith("traces.json"):  # traces hold no quantile
            write_json(path, _old(json.loads(path.read_text(encoding="utf-8"))))


@pytest.mark.slow  # resumes an evaluated toy run
def test_a_run_made_before_the_quantile_rename_resumes_with_nothing_recomputed(
    evaluated, monkeypatch
) -> None:
    """Every cell's config_hash (and the matched random trigger's draw) was computed with the
    quantile under its old name `threshold`, and the manifest's config hash with
    `evaluation.thresholds`: a run made before the rename finds all its work current (that the
    hashes are the old code's: `PINNED_CELLS` above, and the committed runs' manifests in
    tests/test_renamed_names.py)."""
    run, cfg = evaluated
    first = stage_evaluate(run, cfg)  # resumed: every cell is current
    manifest = run.manifest().config_hash
    _as_written_before_the_quantile_rename(run)
    assert '"thresholds"' in run.config_path.read_text(encoding="utf-8")
    cells = sorted(p for p in (run.evaluation / "cells").glob("*.json") if "traces" not in p.name)
    assert any("__random__" in p.name for p in cells) and any("__hybrid__" in p.name for p in cells)
    assert all('"threshold":' in p.read_text(encoding="utf-8") for p in cells)

    old = run.config()  # the old config.json, as the CLI reads it to resume
    assert old == cfg
    notes: list[str] = []
    run.write_config(old, say=notes.append)  # resuming rewrites it under the new names
    assert notes == [] and not (run.root / "config.previous.json").exists()
    assert run.manifest().config_hash == manifest  # the manifest is kept, not started afresh

    def no_cell_runs(tasks: list[Any], *args: Any, **kw: Any) -> list[Any]:
        assert tasks == [], f"recomputed: {[t[0] for t in tasks]}"
        return []

    monkeypatch.setattr(evaluate, "run_tasks", no_cell_runs)
    again = stage_evaluate(run, old)
    assert again.missing_cells == [] and again.config_hash == first.config_hash
    assert again.model_dump() == first.model_dump()  # the same rows, read from the old cells


def test_the_plan_resolves_each_entry_once(host, small_config, monkeypatch) -> None:
    calls: dict[str, int] = {}
    for name in ("size_field", "estimator_config", "backup_spec"):
        real = getattr(components, name)

        def counted(*args: Any, _real: Any = real, _name: str = name, **kw: Any) -> Any:
            calls[_name] = calls.get(_name, 0) + 1
            return _real(*args, **kw)

        monkeypatch.setattr(components, name, counted)
    cfg = small_config()
    plan = Plan.from_config(cfg)
    # one size field; an estimator config per (simulator, task, size); a backup per task
    assert calls == {"size_field": 1, "estimator_config": 2, "backup_spec": 1}
    assert plan.size("toy", "toy", 4).estimator.config["n_members"] == 4
    assert [sp.size for sp in plan.calibrated()] == [4]


@pytest.mark.slow
def test_stages_do_not_resolve_the_config_again(tmp_path, host, small_config, monkeypatch):
    run = RunDir(tmp_path / "run")
    cfg = small_config()
    run.write_config(cfg)  # plans the run

    def forbidden(*_: Any, **__: Any) -> Any:
        raise AssertionError("a stage resolved the config again instead of reading the plan")

    for name in RESOLVERS:
        monkeypatch.setattr(components, name, forbidden)
    monkeypatch.setattr(ComponentRef, "resolved", forbidden)
    stage_rollouts(run, cfg)
    assert len(stage_calibrate(run, cfg)) == 1
    report = stage_evaluate(run, cfg)
    assert report.complete and report.rows


@pytest.fixture(scope="module")
def watched_demo(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[str]]:
    """One toy demo (`DEMO_FLAGS`) run with every resolver watched: its root, and the
    resolvers it called outside planning. Read-only: copy it to write."""
    root = tmp_path_factory.mktemp("demo") / "run"
    planning: list[bool] = []
    outside: list[str] = []
    real_from_config = Plan.from_config.__func__  # type: ignore[attr-defined]

    def from_config(cls: type[Plan], *args: Any, **kw: Any) -> Plan:
        planning.append(True)
        try:
            plan: Plan = real_from_config(cls, *args, **kw)
            return plan
        finally:
            planning.pop()

    with pytest.MonkeyPatch.context() as monkeypatch, builtins_host():
        monkeypatch.setattr(Plan, "from_config", classmethod(from_config))
        for name in RESOLVERS:
            real = getattr(components, name)

            def watched(*args: Any, _real: Any = real, _name: str = name, **kw: Any) -> Any:
                if not planning:
                    outside.append(_name)
                return _real(*args, **kw)

            monkeypatch.setattr(components, name, watched)
        assert main(["demo", "--sims", "toy", "--out", str(root), *DEMO_FLAGS]) == 0
    return root, outside


@pytest.mark.slow
def test_a_demo_resolves_only_while_planning(watched_demo: tuple[Path, list[str]]) -> None:
    _, outside = watched_demo
    assert outside == []


@pytest.mark.slow
def test_plan_json_records_the_run_and_a_resumed_run_is_identical(
    watched_demo: tuple[Path, list[str]], tmp_path: Path, host: Any
) -> None:
    root = copy_run(watched_demo[0], tmp_path / "run")  # the watch only counts calls
    plan = json.loads((root / "plan.json").read_text())
    manifest = json.loads((root / "manifest.json").read_text())
    cfg = json.loads((root / "config.json").read_text())
    # the hash of config.json as it was written before evaluation.thresholds was renamed
    assert plan["config_hash"] == manifest["config_hash"] == config_hash(legacy_names(cfg))
    assert plan["inputs"] == manifest["inputs"]
    (entry,) = plan["tasks"]
    sizes = {s["size"]: s for s in entry["sizes"]}
    assert sorted(sizes) == cfg["evaluation"]["sizes"]
    m5 = sizes[5]
    assert m5["estimator"]["config"]["n_members"] == 5
    with h5py.File(root / m5["rollouts"], "r") as fh:
        assert fh["data"].attrs["pipeline_hash"] == m5["rollouts_hash"]
        env_args = json.loads(fh["data"].attrs["env_args"])
    assert env_args["estimator"] == m5["estimator"]
    assert (root / m5["thresholds"]).is_file()
    assert "rollouts" not in sizes[1]  # M = 1 is never calibrated

    cells = sorted((root / plan["cells"]).glob("*.json"))
    before = {p.name: p.read_bytes() for p in cells}
    report = (root / "evaluation" / "report.json").read_bytes()
    assert main(["demo", "--sims", "toy", "--out", str(root), *DEMO_FLAGS]) == 0
    assert {p.name: p.read_bytes() for p in cells} == before  # no cell ran again
    assert (root / "evaluation" / "report.json").read_bytes() == report
    assert json.loads((root / "plan.json").read_text()) == plan
    # a comparison plans its own config (not the run's): the run's plan.json stays
    assert main(["compare", str(root), "--source", "toy", "--sims", "toy"]) == 0
    assert json.loads((root / "plan.json").read_text()) == plan
