"""The shielded evaluation sweep: size x threshold x task x simulator x seed group.

A cell is one seed group of one row (simulator, task, mode, size, threshold); mode is
``"ensemble"`` (threshold none: the ensemble alone), ``"hybrid"`` (the Shield with theta_q and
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
from pathlib import Path
from typing import Any

import numpy as np

from ..atomic import write_json, write_text
from ..datasets import file_sha256
from ..errors import ConfigError
from ..schemas import Thresholds, validate_model
from .components import estimator_config, make_backup, make_env, make_estimator, make_switcher
from .config import CellResult, EvaluationReport, PipelineConfig, RowSummary, Stat, config_hash
from .executors import run_tasks
from .runner import BackupPolicy, EnsemblePolicy, ShieldPolicy, run_episodes
from .tables import csv_table, markdown_table

ThresholdsSource = dict[tuple[str, str, int], Path]  # (simulator, task, size) -> thresholds.json


def _q_label(q: float | str | None) -> str:
    return "none" if q in (None, "none") else f"q{float(q):.2f}"


def uncalibrated_rows(cfg: PipelineConfig, thresholds: ThresholdsSource) -> list[str]:
    """Hybrid rows that cannot run because their size has no thresholds file."""
    return [
        f"{sim}/{task} M={k} θ{q}"
        for sim in cfg.simulators for task in cfg.tasks for k in cfg.evaluation.sizes
        for q in cfg.evaluation.thresholds
        if q != "none" and k >= 2
        and not (thresholds.get((sim, task, k)) is not None and thresholds[(sim, task, k)].exists())
    ]  # fmt: skip


def cell_specs(
    cfg: PipelineConfig, thresholds: ThresholdsSource, strict: bool = False
) -> list[dict[str, Any]]:
    """Every cell of the sweep, each a JSON-able spec that fully determines its result.

    A hybrid row whose thresholds are missing raises with `strict`, else is left out (and is
    listed by `uncalibrated_rows`, which the report and the tables show).
    """
    ev = cfg.evaluation
    specs = []
    for sim in cfg.simulators:
        for task in cfg.tasks:
            rows: list[tuple[str, int | None, float | str | None]] = []
            for k in ev.sizes:
                for q in ev.thresholds:
                    if q == "none":
                        rows.append(("ensemble", k, "none"))
                    elif k >= 2:  # one member has zero variance: nothing to threshold
                        rows.append(("hybrid", k, float(q)))
            if ev.backup_only:
                rows.append(("backup", None, None))
            for mode, size, thr in rows:
                th_path = thresholds.get((sim, task, size)) if mode == "hybrid" and size else None
                if mode == "hybrid" and (th_path is None or not th_path.exists()):
                    if strict:
                        raise ConfigError(
                            f"no thresholds for {sim}/{task} with M={size}. Fix: run "
                            "`safechem-shield calibrate --grid` for this size (or drop the "
                            "size from --sizes)."
                        )
                    continue  # reported by `uncalibrated_rows`
                for g in range(ev.n_groups):
                    base = ev.seed + g * ev.episodes_per_group
                    spec: dict[str, Any] = {
                        "simulator": sim,
                        "task": task,
                        "mode": mode,
                        "size": size,
                        "threshold": thr,
                        "group": g,
                        "seeds": [base + i for i in range(ev.episodes_per_group)],
                        "n_envs": ev.n_envs,
                        "n_traces": ev.n_traces if g == 0 else 0,
                        "max_episode_steps": cfg.max_episode_steps,
                        "simulator_config": cfg.simulator_config.get(sim, {}),
                        "backup": cfg.backup_for(sim).model_dump(mode="json"),
                        "components": cfg.components,
                        "latch": cfg.latch,
                        "switcher": cfg.switcher,
                        "min_components": cfg.grid.min_components,
                        "estimator": None
                        if mode == "backup"
                        else {
                            "name": cfg.estimator.name,
                            "config": estimator_config(cfg, sim, task, int(size or 1)),
                        },
                        "thresholds": str(th_path) if th_path else None,
                        "thresholds_sha256": file_sha256(th_path) if th_path else None,
                    }
                    spec["cell_id"] = f"{sim}__{task}__{mode}__m{size or 0}__{_q_label(thr)}__g{g}"
                    spec["config_hash"] = config_hash(
                        {key: v for key, v in spec.items() if key not in ("thresholds", "cell_id")}
                    )
                    specs.append(spec)
    return specs


def run_cell(cfg_data: dict[str, Any], spec: dict[str, Any], out_dir: str) -> dict[str, Any]:
    """Run one cell and write its result file (a picklable executor task)."""
    cfg = PipelineConfig.model_validate(cfg_data)
    t0 = time.perf_counter()
    sim, task, mode = spec["simulator"], spec["task"], spec["mode"]
    seeds = list(spec["seeds"])
    env = make_env(cfg, sim, task, min(int(spec["n_envs"]), len(seeds)))
    window = n_peaks = None
    try:
        backup = make_backup(cfg, sim, task)
        if mode == "backup":
            policy: Any = BackupPolicy(backup)
        else:
            from ..shield import Shield

            est = make_estimator(cfg, sim, task, int(spec["size"]))
            th: Thresholds | None = None
            if mode == "hybrid":
                th = Thresholds.load(spec["thresholds"])
                window = th.window if th.window is not None else 10
                n_peaks = th.n_peaks if th.n_peaks is not None else 8
            switcher = make_switcher(cfg, window or 10, n_peaks or 8)
            shield = Shield(
                est,
                switcher,
                backup,
                th,
                quantile=float(spec["threshold"]) if th is not None else 0.95,
                components=list(spec["components"]),
            )
            policy = ShieldPolicy(shield) if mode == "hybrid" else EnsemblePolicy(est)
        trace_seeds = seeds[: int(spec["n_traces"])]
        episodes = run_episodes(env, policy, seeds, trace_seeds=trace_seeds)
    finally:
        env.close()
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
        threshold=spec["threshold"],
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
    """One row per (simulator, task, mode, size, threshold), mean +- sd over its groups."""
    by_row: dict[tuple[Any, ...], list[CellResult]] = {}
    groups: dict[tuple[Any, ...], list[int]] = {}
    for spec in expected:
        key = (spec["simulator"], spec["task"], spec["mode"], spec["size"], spec["threshold"])
        by_row.setdefault(key, [])
        groups.setdefault(key, []).append(int(spec["group"]))
    for c in cells:
        by_row[(c.simulator, c.task, c.mode, c.size, c.threshold)].append(c)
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
                threshold=key[4],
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


def run_sweep(
    cfg: PipelineConfig,
    thresholds: ThresholdsSource,
    out_dir: str | os.PathLike[str],
    progress: Callable[[Any], None] | None = None,
    figures: bool = True,
    reuse: Sequence[str | os.PathLike[str]] = (),
) -> EvaluationReport:
    """Run (or resume) the sweep into `out_dir`; write the report, tables and figures.

    A cell whose result is already in `out_dir` (or in one of the `reuse` cell directories,
    e.g. the run's evaluation when comparing simulators) with the same spec hash is not run
    again; a reused one is copied into `out_dir`, which stays self-contained.
    """
    out = Path(out_dir)
    cell_dir = out / "cells"
    specs = cell_specs(cfg, thresholds)
    data = cfg.model_dump(mode="json")
    have: dict[str, CellResult] = {}
    todo = []
    for spec in specs:
        name = f"{spec['cell_id']}.json"
        cell = load_cell(cell_dir / name, spec["config_hash"])
        for other in reuse:
            if cell is None:
                cell = load_cell(Path(other) / name, spec["config_hash"])
                if cell is not None:
                    write_json(cell_dir / name, cell.model_dump(mode="json"))
        if cell is not None:
            have[spec["cell_id"]] = cell
        else:
            todo.append((spec["cell_id"], run_cell, (data, spec, str(cell_dir))))
    outcomes = run_tasks(todo, cfg.executor, on_done=progress)
    errors = {o.key: o.error for o in outcomes if not o.ok}
    for o in outcomes:
        if o.ok:
            have[o.key] = validate_model(CellResult, o.result, source=o.key)
            path = cell_dir / f"{o.key}.json"
            if not path.exists():  # a remote worker (Ray cluster) may not share this disk
                write_json(path, o.result)
    missing = [s["cell_id"] for s in specs if s["cell_id"] not in have]
    cells = [have[s["cell_id"]] for s in specs if s["cell_id"] in have]
    report = EvaluationReport(
        config_hash=config_hash([s["config_hash"] for s in specs]),
        simulators=list(cfg.simulators),
        tasks=list(cfg.tasks),
        sizes=list(cfg.evaluation.sizes),
        thresholds=list(cfg.evaluation.thresholds),
        n_groups=cfg.evaluation.n_groups,
        episodes_per_group=cfg.evaluation.episodes_per_group,
        rows=summarise(cells, specs),
        missing_cells=missing,
        uncalibrated=uncalibrated_rows(cfg, thresholds),
        complete=not missing,
        thresholds_source={
            f"{s}/{t}/m{k}": file_sha256(p)
            for (s, t, k), p in sorted(thresholds.items())
            if p.exists()
        },
    )
    write_json(out / "report.json", report.model_dump(mode="json"))
    if errors:
        write_json(out / "errors.json", errors)
    write_tables(report, out)
    if figures:
        write_figures(report, cells, out / "figures")
    return report


# ------------------------------------------------------------------------------ outputs


def _pct(s: Stat | None) -> str:
    if s is None or s.mean is None:
        return "--"
    return f"{100 * s.mean:.1f} ± {100 * (s.sd or 0.0):.1f}"


def _row_label(r: RowSummary) -> str:
    if r.missing_groups:
        return f" (missing groups {r.missing_groups})"
    return ""


def paper_tables(report: EvaluationReport) -> dict[str, tuple[list[str], list[list[Any]]]]:
    """The paper's tables: ensemble size (success of 'none'), success and violations by
    size x threshold per (simulator, task), and every metric per row."""
    out: dict[str, tuple[list[str], list[list[Any]]]] = {}
    labels = [str(q) if q == "none" else f"θ{float(q):.2f}" for q in report.thresholds]
    index: dict[tuple[Any, ...], RowSummary] = {
        (r.simulator, r.task, r.mode, r.size, r.threshold): r for r in report.rows
    }
    for metric, name in (("success_rate", "success"), ("violation_rate", "violations")):
        head = ["size"] + [
            f"{s}/{t} {lab}" for s in report.simulators for t in report.tasks for lab in labels
        ]
        body: list[list[Any]] = []
        for k in report.sizes:
            line: list[Any] = [k]
            for s in report.simulators:
                for t in report.tasks:
                    for q in report.thresholds:
                        mode = "ensemble" if q == "none" else "hybrid"
                        r = index.get((s, t, mode, k, q))
                        if r is not None:
                            line.append(_pct(getattr(r, metric)) + _row_label(r))
                        else:  # one member has no variance; n/c: no thresholds calibrated
                            line.append("n/c" if mode == "hybrid" and k >= 2 else "--")
            body.append(line)
        base = [
            index.get((s, t, "backup", None, None)) for s in report.simulators for t in report.tasks
        ]
        if any(base):
            line = ["backup only"]
            for r in base:
                line += [_pct(getattr(r, metric)) if r else "--"] + [""] * (len(labels) - 1)
            body.append(line)
        out[name] = (head, body)
    head = ["simulator", "task", "size", "success"]
    body = []
    for k in report.sizes:
        for s in report.simulators:
            for t in report.tasks:
                r = index.get((s, t, "ensemble", k, "none"))
                body.append([s, t, k, _pct(r.success_rate) if r else "--"])
    out["ensemble_size"] = (head, body)
    head = [
        "simulator",
        "task",
        "mode",
        "size",
        "threshold",
        "episodes",
        "success %",
        "violation %",
        "violations by kind %",
        "intervention %",
        "mean switch step",
        "completion time s",
        "missing groups",
    ]
    body = []
    for r in report.rows:
        kinds = "; ".join(f"{k}: {_pct(v)}" for k, v in r.violation_by_kind.items()) or "--"
        body.append(
            [
                r.simulator,
                r.task,
                r.mode,
                r.size,
                r.threshold,
                r.episodes,
                _pct(r.success_rate),
                _pct(r.violation_rate),
                kinds,
                _pct(r.intervention_rate),
                _mean_sd(r.mean_switch_step),
                _mean_sd(r.completion_time_s),
                r.missing_groups or "",
            ]
        )
    out["details"] = (head, body)
    return out


def _mean_sd(s: Stat) -> str:
    return "--" if s.mean is None else f"{s.mean:.2f} ± {s.sd or 0.0:.2f}"


def write_tables(report: EvaluationReport, out: Path) -> None:
    """tables/<name>.md and .csv for every table of `paper_tables`."""
    for name, (head, body) in paper_tables(report).items():
        write_text(out / "tables" / f"{name}.md", markdown_table(head, body))
        write_text(out / "tables" / f"{name}.csv", csv_table(head, body))
    if report.uncalibrated:
        write_text(
            out / "tables" / "UNCALIBRATED.md",
            "hybrid rows not run (no thresholds: "
            "no successful rollouts to calibrate on, or calibrate was not run):\n"
            + "".join(f"- {c}\n" for c in report.uncalibrated),
        )
    if report.missing_cells:
        write_text(
            out / "tables" / "MISSING.md",
            "cells without a result (a worker died):\n"
            + "".join(f"- {c}\n" for c in report.missing_cells),
        )


def write_figures(report: EvaluationReport, cells: list[CellResult], out: Path) -> None:
    """Success/violations vs threshold per (simulator, task); sigma2 traces of hybrid cells."""
    from .figures import sweep_figure, trace_figure

    for s in report.simulators:
        for t in report.tasks:
            sweep_figure(report.rows, t, s, out / f"sweep__{s}__{t}.png")
    for c in cells:
        if c.mode == "hybrid" and c.traces and c.size == max(report.sizes):
            trace_figure(
                c.traces,
                f"{c.simulator}/{c.task} M={c.size} θ{c.threshold}",
                out / f"traces__{c.cell_id}.png",
            )
