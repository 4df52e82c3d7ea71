"""The shielded evaluation sweep: size x quantile x task x simulator x seed group.

A cell is one seed group of one row (simulator, task, mode, size, quantile); mode is
``"ensemble"`` (quantile none: the ensemble alone), ``"hybrid"`` (the Shield with theta_q and
the calibrated window / n_peaks) or ``"backup"`` (the backup alone, the baseline). Every row of
a (simulator, task) uses the same episode seeds, so rows differ only by the controller. Each
cell's result is written atomically by the worker that ran it, with the hash of everything that
determines it; a rerun skips cells whose file exists with the same hash, and cells that have no
result are listed in the report (`missing_cells`) and shown in the tables, never dropped.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..atomic import write_json
from ..datasets import file_sha256
from ..errors import ConfigError
from ..plugins import get_host
from ..schema_base import old_spelling
from ..schemas import Thresholds, validate_model
from .baselines import ScheduledSwitcher, TriggerPolicy, matched_schedule, withdraw_seed
from .components import ComponentSpec, SwitcherSpec
from .config import (
    CellResult,
    EvaluationReport,
    PipelineConfig,
    ReportWarning,
    RowSummary,
    Stat,
    config_hash,
)
from .detection import run_detection
from .detection_figures import write_detection_figures
from .executors import run_tasks
from .grid import chosen_settings
from .names import ROW_KEY
from .outputs import write_detection_outputs, write_figures, write_tables
from .plan import Plan
from .runner import BackupPolicy, EnsemblePolicy, ShieldPolicy, run_episodes
from .summary import (
    calibration_checks,
    detector_checks,
    envelope_checks,
    headline,
    outcome_checks,
    trigger_comparisons,
)
from .traces import TRACES_SUFFIX, write_traces

ThresholdsSource = dict[tuple[str, str, int], Path]  # (simulator, task, size) -> thresholds.json


@dataclass(frozen=True)
class CellParts:
    """What a cell's worker builds (from the plan; picklable): the simulator, the backup, the
    estimator (None for the backup alone) and the configured switcher."""

    env: ComponentSpec
    backup: ComponentSpec
    estimator: ComponentSpec | None
    switcher: SwitcherSpec

    @classmethod
    def of(cls, plan: Plan, spec: dict[str, Any]) -> CellParts:
        tp = plan.task(spec["simulator"], spec["task"])
        est = None if spec["mode"] == "backup" else tp.sizes[int(spec["size"])].estimator
        return cls(tp.env, tp.backup, est, plan.switcher)


def _q_label(q: float | str | None) -> str:
    return "none" if q in (None, "none") else f"q{float(q):.2f}"


def uncalibrated_rows(cfg: PipelineConfig, thresholds: ThresholdsSource) -> list[str]:
    """Hybrid rows that cannot run because their size has no thresholds file."""
    return [
        f"{sim}/{task} M={k} θ{q}"
        for sim in cfg.simulators for task in cfg.tasks for k in cfg.evaluation.sizes
        for q in cfg.evaluation.quantiles
        if q != "none" and k >= 2
        and not (thresholds.get((sim, task, k)) is not None and thresholds[(sim, task, k)].exists())
    ] + [
        f"{sim}/{task} M={k} progress"
        for sim in cfg.simulators for task in cfg.tasks for k in cfg.evaluation.sizes
        if k >= 2 and cfg.evaluation.progress_baseline is not None
        and not (thresholds.get((sim, task, k)) is not None and thresholds[(sim, task, k)].exists())
    ]  # fmt: skip


def random_specs(
    specs: list[dict[str, Any]], results: dict[str, CellResult]
) -> list[dict[str, Any]]:
    """The matched random trigger of every hybrid cell (`baselines.matched_schedule`).

    Each is the hybrid cell's spec with mode ``random`` and the permuted switch steps; a hybrid
    cell without a result still gets its random spec (with no schedule it is listed missing).
    """
    out = []
    for spec in specs:
        if spec["mode"] != "hybrid":
            continue
        hybrid = results.get(spec["cell_id"])
        alone = results.get(
            f"{spec['simulator']}__{spec['task']}__ensemble__m{spec['size']}__none__g{spec['group']}"
        )
        lengths = dict(zip(alone.seeds, alone.length)) if alone is not None else None
        r = dict(spec)
        r["mode"] = "random"
        r["test_traces"] = False
        r["schedule"] = (
            {str(k): v for k, v in matched_schedule(hybrid, lengths).items()}
            if hybrid is not None
            else None
        )
        # every hand-over counted (`baselines`): in the hash, so cells of the random trigger
        # that took the envelope's hand-overs on top of the shield's count are run again
        r["matched_on"] = "all_hand_overs"
        r["cell_id"] = spec["cell_id"].replace("__hybrid__", "__random__")
        r["config_hash"] = spec_hash(r)
        out.append(r)
    return out


def cell_specs(
    cfg: PipelineConfig,
    thresholds: ThresholdsSource,
    strict: bool = False,
    *,
    plan: Plan | None = None,
) -> list[dict[str, Any]]:
    """Every cell of the sweep, each a JSON-able spec that fully determines its result.

    A hybrid row whose thresholds are missing raises with `strict`, else is left out (and is
    listed by `uncalibrated_rows`, which the report and the tables show). `plan`: the run's
    (`Plan.from_config(cfg)` without).
    """
    plan = plan if plan is not None else Plan.from_config(cfg)
    specs = []
    for tp in plan.tasks:
        for mode, size, q in _rows(cfg):
            needs_th = mode in ("hybrid", "progress")
            th_path = thresholds.get((tp.simulator, tp.task, size)) if needs_th and size else None
            if needs_th and (th_path is None or not th_path.exists()):
                if strict:
                    raise ConfigError(
                        f"no thresholds for {tp.simulator}/{tp.task} with M={size}. Fix: run "
                        "`safechem-shield calibrate --grid` for this size (or drop the "
                        "size from --sizes)."
                    )
                continue  # reported by `uncalibrated_rows`
            row = _row_spec(cfg, plan, tp.simulator, tp.task, mode, size, q, th_path)
            specs += [_group_spec(cfg, row, g) for g in range(cfg.evaluation.n_groups)]
    return specs


def _rows(cfg: PipelineConfig) -> list[tuple[str, int | None, float | str | None]]:
    """The sweep's rows of one (simulator, task): `(mode, size, quantile)`."""
    ev = cfg.evaluation
    rows: list[tuple[str, int | None, float | str | None]] = []
    for k in ev.sizes:
        for q in ev.quantiles:
            if q == "none":
                rows.append(("ensemble", k, "none"))
            elif k >= 2:  # one member has zero variance: nothing to threshold
                rows.append(("hybrid", k, float(q)))
        if ev.progress_baseline is not None and k >= 2:
            rows.append(("progress", k, None))
    if ev.backup_only:
        rows.append(("backup", None, None))
    return rows


def _row_spec(
    cfg: PipelineConfig,
    plan: Plan,
    sim: str,
    task: str,
    mode: str,
    size: int | None,
    q: float | str | None,
    th_path: Path | None,
) -> dict[str, Any]:
    """What the groups of one row share (the thresholds file read once per row)."""
    ev = cfg.evaluation
    tp = plan.task(sim, task)
    return {
        "simulator": sim,
        "task": task,
        "mode": mode,
        "size": size,
        "quantile": q,
        "n_envs": ev.n_envs,
        "max_episode_steps": cfg.max_episode_steps,
        "simulator_config": cfg.simulator_config.get(sim, {}),
        "backup": tp.backup_ref,
        "components": cfg.components,
        "latch": cfg.latch,
        "switcher": cfg.switcher.model_dump(mode="json")
        if mode != "progress"
        else ev.progress_baseline.model_dump(mode="json")
        if ev.progress_baseline is not None
        else None,
        "switcher_settings": chosen_settings(th_path) if mode == "hybrid" else None,
        "test_traces": mode == "ensemble",
        "min_components": cfg.grid.min_components,
        "estimator": None if mode == "backup" else tp.sizes[int(size or 1)].estimator.as_dict(),
        "thresholds": str(th_path) if th_path else None,
        "thresholds_sha256": file_sha256(th_path) if th_path else None,
    }


def _group_spec(cfg: PipelineConfig, row: dict[str, Any], g: int) -> dict[str, Any]:
    """Group `g` of a row: its seeds, its id and the hash that marks its result current (over
    the keys every run has hashed, in sorted order: a resumed run finds its cells)."""
    ev = cfg.evaluation
    base = ev.seed + g * ev.episodes_per_group
    spec: dict[str, Any] = {
        **row,
        "group": g,
        "seeds": [base + i for i in range(ev.episodes_per_group)],
        "n_traces": ev.n_traces if g == 0 else 0,
    }
    sim, task, mode, size = row["simulator"], row["task"], row["mode"], row["size"]
    spec["cell_id"] = f"{sim}__{task}__{mode}__m{size or 0}__{_q_label(row['quantile'])}__g{g}"
    spec["config_hash"] = spec_hash(spec)
    return spec


def spec_hash(spec: dict[str, Any]) -> str:
    """The `config_hash` that marks a cell's result current: over the spec's keys but its id,
    its hash and the thresholds file's path (its sha256 is in), with ``quantile`` under its
    old name ``threshold``: every cell written before the rename was hashed so, and a resumed
    run must find it (`names`)."""
    kept = {
        key: v for key, v in spec.items() if key not in ("thresholds", "cell_id", "config_hash")
    }
    return config_hash(old_spelling(kept, *ROW_KEY))


def _policy(parts: CellParts, spec: dict[str, Any], backup: Any) -> tuple[Any, Any, Any]:
    """The cell's controller: `(policy, window, n_peaks)`."""
    mode = spec["mode"]
    if mode == "backup" or parts.estimator is None:
        return BackupPolicy(backup), None, None
    from ..shield import Shield

    est = parts.estimator.build()
    if mode == "ensemble":
        return EnsemblePolicy(est), None, None
    th = Thresholds.load(spec["thresholds"]) if spec.get("thresholds") else None
    window = n_peaks = None
    if mode in ("hybrid", "random") and th is not None:
        window, n_peaks = th.window, th.n_peaks
    switcher: Any
    if mode == "random":
        switcher = ScheduledSwitcher(
            {int(k): v for k, v in spec["schedule"].items()}, withdraw_seed=withdraw_seed(spec)
        )
    elif mode == "progress":
        ref = spec["switcher"]
        switcher = get_host().create("switcher", ref["name"], **ref["config"])
    else:
        settings = spec.get("switcher_settings")
        if settings is None:  # thresholds from before the grid recorded its settings
            settings = {"window": window or 10, "n_peaks": n_peaks or 8}
        switcher = parts.switcher.build(settings)
    shield = Shield(
        est,
        switcher,
        backup,
        th,
        quantile=float(spec["quantile"]) if mode in ("hybrid", "random") else _any_q(th),
        components=list(spec["components"]),
        # simulated time is not wall time: a wall-clock budget would make a cell's result
        # depend on the machine's load (a rerun must give the same report); a robot's loop
        # keeps the Shield's default budgets
        step_budget_s=None,
        backup_budget_s=None,
    )
    if mode == "random":
        return TriggerPolicy(shield, switcher), window, n_peaks
    return ShieldPolicy(shield), window, n_peaks


def _any_q(th: Thresholds | None) -> float:
    """A quantile the thresholds have (the Shield needs one; rows that ignore θ use it)."""
    return float(th.quantiles[0]) if th is not None and th.quantiles else 0.95


def run_cell(parts: CellParts, spec: dict[str, Any], out_dir: str) -> dict[str, Any]:
    """Run one cell and write its result file (a picklable executor task: `parts` are the
    plan's specs of what to build).

    An ensemble-alone cell also writes its episodes' per-step records (`traces`): they are the
    held-out test set of the detector metrics.
    """
    t0 = time.perf_counter()
    sim, task, mode = spec["simulator"], spec["task"], spec["mode"]
    seeds = list(spec["seeds"])
    env = parts.env.build(n_envs=min(int(spec["n_envs"]), len(seeds)))
    record = mode == "ensemble" and bool(spec.get("test_traces"))
    try:
        policy, window, n_peaks = _policy(parts, spec, parts.backup.build())
        trace_seeds = seeds[: int(spec["n_traces"])]
        episodes = run_episodes(env, policy, seeds, trace_seeds=trace_seeds, record=record)
    finally:
        env.close()
    if record:
        write_traces(Path(out_dir) / f"{spec['cell_id']}{TRACES_SUFFIX}", episodes)
    traces = [
        {
            "seed": ep.seed,
            "sigma2": np.round(ep.sigma2[:, list(spec["components"])], 12).tolist()
            if ep.sigma2 is not None
            else [],
            "switch_step": ep.switch_step,
            "success": ep.success,
            "violation_kind": ep.violation_kind,
        }
        for ep in episodes
        if ep.seed in set(trace_seeds)
    ]
    result = CellResult(
        cell_id=spec["cell_id"],
        config_hash=spec["config_hash"],
        simulator=sim,
        task=task,
        mode=mode,
        size=spec["size"],
        quantile=spec["quantile"],
        group=int(spec["group"]),
        seeds=seeds,
        thresholds_sha256=spec["thresholds_sha256"],
        window=window,
        n_peaks=n_peaks,
        n_episodes=len(episodes),
        success=[ep.success for ep in episodes],
        violation_kind=[ep.violation_kind for ep in episodes],
        switched=[ep.switched for ep in episodes],
        switch_step=[ep.switch_step for ep in episodes],
        length=[ep.length for ep in episodes],
        fault=[ep.fault for ep in episodes],
        traces=traces,
        wall_s=0.0,
    )
    data = result.model_dump(mode="json")
    data["wall_s"] = round(time.perf_counter() - t0, 3)
    write_json(Path(out_dir) / f"{spec['cell_id']}.json", data)
    return data


def load_cell(path: Path, expect_hash: str) -> CellResult | None:
    """A cell's result if its file exists, is valid and matches `expect_hash`."""
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        cell: CellResult = validate_model(CellResult, data, source=str(path))
    except (ValueError, ConfigError):
        return None
    return cell if cell.config_hash == expect_hash else None


def _stat(values: list[float]) -> Stat:
    vals = [v for v in values if v is not None and not np.isnan(v)]
    if not vals:
        return Stat(mean=None, sd=None, n=0)
    sd = float(np.std(vals, ddof=1)) if len(vals) > 1 else 0.0
    return Stat(mean=float(np.mean(vals)), sd=sd, n=len(vals))


def summarise(
    cells: list[CellResult], expected: list[dict[str, Any]], control_dt_s: float = 0.02
) -> list[RowSummary]:
    """One row per (simulator, task, mode, size, quantile), mean +- sd over its groups."""
    by_row: dict[tuple[Any, ...], list[CellResult]] = {}
    groups: dict[tuple[Any, ...], list[int]] = {}
    for spec in expected:
        key = (spec["simulator"], spec["task"], spec["mode"], spec["size"], spec["quantile"])
        by_row.setdefault(key, [])
        groups.setdefault(key, []).append(int(spec["group"]))
    for c in cells:
        by_row[(c.simulator, c.task, c.mode, c.size, c.quantile)].append(c)
    rows = []
    for key, cs in by_row.items():
        cs = sorted(cs, key=lambda c: c.group)
        kinds = sorted({k for c in cs for k in c.violation_kind if k})

        def mean_of(values: list[bool]) -> float:
            return float(np.mean(values)) if values else float("nan")

        rows.append(
            RowSummary(
                simulator=key[0],
                task=key[1],
                mode=key[2],
                size=key[3],
                quantile=key[4],
                groups=len(cs),
                episodes=sum(c.n_episodes for c in cs),
                success_rate=_stat([mean_of(c.success) for c in cs]),
                violation_rate=_stat(
                    [mean_of([v is not None for v in c.violation_kind]) for c in cs]
                ),
                violation_by_kind={
                    k: _stat([mean_of([v == k for v in c.violation_kind]) for c in cs])
                    for k in kinds
                },
                intervention_rate=_stat([mean_of(c.switched) for c in cs]),
                mean_switch_step=_stat(
                    [
                        float(np.mean([s for s in c.switch_step if s >= 0]))
                        if any(s >= 0 for s in c.switch_step)
                        else float("nan")
                        for c in cs
                    ]
                ),
                completion_time_s=_stat(
                    [
                        float(np.mean([n for n, ok in zip(c.length, c.success) if ok]))
                        * control_dt_s
                        if any(c.success)
                        else float("nan")
                        for c in cs
                    ]
                ),
                missing_groups=sorted(set(groups[key]) - {c.group for c in cs}),
            )
        )
    return rows


def _run_specs(
    cfg: PipelineConfig,
    plan: Plan,
    specs: list[dict[str, Any]],
    cell_dir: Path,
    reuse: Sequence[str | os.PathLike[str]],
    have: dict[str, CellResult],
    progress: Callable[[Any], None] | None,
) -> dict[str, str]:
    """Run the cells of `specs` without a current result (filling `have`); their errors."""
    todo = []
    for spec in specs:
        name = f"{spec['cell_id']}.json"
        cell = load_cell(cell_dir / name, spec["config_hash"])
        for other in reuse:
            if cell is None:
                cell = load_cell(Path(other) / name, spec["config_hash"])
                if cell is not None:
                    write_json(cell_dir / name, cell.model_dump(mode="json"))
                    _copy_traces(Path(other), cell_dir, spec["cell_id"])
        if cell is not None and spec.get("test_traces"):
            if not (cell_dir / f"{spec['cell_id']}{TRACES_SUFFIX}").exists():
                cell = None  # its test traces are gone: run it again
        if cell is not None:
            have[spec["cell_id"]] = cell
        else:
            parts = CellParts.of(plan, spec)
            todo.append((spec["cell_id"], run_cell, (parts, spec, str(cell_dir))))
    outcomes = run_tasks(todo, cfg.executor, on_done=progress)
    for o in outcomes:
        if o.ok:
            have[o.key] = validate_model(CellResult, o.result, source=o.key)
            path = cell_dir / f"{o.key}.json"
            if not path.exists():  # a remote worker (Ray cluster) may not share this disk
                write_json(path, o.result)
    return {o.key: str(o.error) for o in outcomes if not o.ok}


def _copy_traces(src_dir: Path, dst_dir: Path, cell_id: str) -> None:
    src = src_dir / f"{cell_id}{TRACES_SUFFIX}"
    if src.exists():
        import shutil

        from ..atomic import atomic_path

        with atomic_path(dst_dir / src.name) as tmp:
            shutil.copyfile(src, tmp)


def _run_cells(
    cfg: PipelineConfig,
    plan: Plan,
    thresholds: ThresholdsSource,
    cell_dir: Path,
    reuse: Sequence[str | os.PathLike[str]],
    progress: Callable[[Any], None] | None,
) -> tuple[list[dict[str, Any]], dict[str, CellResult], dict[str, str]]:
    """Run (or reuse) every cell of the sweep: the grid, then the random-trigger cells that
    need the hybrid cells' switch steps. Returns the specs, the results by cell id and the
    errors by cell id."""
    specs = cell_specs(cfg, thresholds, plan=plan)
    have: dict[str, CellResult] = {}
    errors = _run_specs(cfg, plan, specs, cell_dir, reuse, have, progress)
    if cfg.evaluation.random_trigger:  # phase 2: needs the hybrid cells' switch steps
        randoms = random_specs(specs, have)
        errors.update(
            _run_specs(
                cfg,
                plan,
                [r for r in randoms if r["schedule"] is not None],
                cell_dir,
                reuse,
                have,
                progress,
            )
        )
        specs = specs + randoms
    return specs, have, errors


def run_sweep(
    cfg: PipelineConfig,
    thresholds: ThresholdsSource,
    out_dir: str | os.PathLike[str],
    progress: Callable[[Any], None] | None = None,
    figures: bool = True,
    reuse: Sequence[str | os.PathLike[str]] = (),
    rollouts_of: Callable[[str, str, int], Path] | None = None,
    *,
    plan: Plan | None = None,
) -> EvaluationReport:
    """Run (or resume) the sweep into `out_dir`; write the report, tables and figures.

    A cell whose result is already in `out_dir` (or in one of the `reuse` cell directories,
    e.g. the run's evaluation when comparing simulators) with the same spec hash is not run
    again; a reused one is copied into `out_dir`, which stays self-contained. `plan`: the
    run's (`Plan.from_config(cfg)` without).
    """
    out = Path(out_dir)
    cell_dir = out / "cells"
    plan = plan if plan is not None else Plan.from_config(cfg)
    specs, have, errors = _run_cells(cfg, plan, thresholds, cell_dir, reuse, progress)
    missing = [s["cell_id"] for s in specs if s["cell_id"] not in have]
    cells = [have[s["cell_id"]] for s in specs if s["cell_id"] in have]
    rows = summarise(cells, specs)
    detection, skipped = run_detection(cfg, thresholds, cell_dir, rollouts_of)
    comparisons = trigger_comparisons(cells)
    present = {key: p for key, p in thresholds.items() if p.exists()}
    warnings = (
        calibration_checks(present)
        + detector_checks(detection, cfg.grid.quantile)
        + outcome_checks(rows, comparisons)
        + envelope_checks(cells)
        + [ReportWarning(code="no-detector-metrics", ok=False, message=m) for m in skipped]
    )
    report = EvaluationReport(
        config_hash=config_hash([s["config_hash"] for s in specs]),
        simulators=list(cfg.simulators),
        tasks=list(cfg.tasks),
        sizes=list(cfg.evaluation.sizes),
        quantiles=list(cfg.evaluation.quantiles),
        n_groups=cfg.evaluation.n_groups,
        episodes_per_group=cfg.evaluation.episodes_per_group,
        rows=rows,
        missing_cells=missing,
        uncalibrated=uncalibrated_rows(cfg, thresholds),
        complete=not missing,
        thresholds_source={
            f"{s}/{t}/m{k}": file_sha256(p)
            for (s, t, k), p in sorted(thresholds.items())
            if p.exists()
        },
        detection=detection,
        triggers=comparisons,
        warnings=warnings,
        headline=headline(comparisons),
    )
    write_json(out / "report.json", report.model_dump(mode="json"))
    if errors:
        write_json(out / "errors.json", errors)
    write_tables(report, out)
    write_detection_outputs(report, out)
    if figures:
        write_figures(report, cells, out / "figures")
        present = {key: p for key, p in thresholds.items() if p.exists()}
        write_detection_figures(
            report.detection, cell_dir, present, cfg.grid.quantile, cfg.evaluation.n_groups,
            out / "figures",
        )  # fmt: skip
    return report
