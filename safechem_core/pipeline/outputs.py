"""The sweep's tables and figures: the paper's tables, the detector metrics, the baselines."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..atomic import write_text
from .config import CellResult, EvaluationReport, RowSummary, Stat
from .tables import csv_table, markdown_table


def _stat(s: Stat | None, scale: float, digits: int) -> str:
    """``mean ± sd`` over the seed groups (times `scale`); the mean alone from one group, whose
    "± 0.0" would read as certainty."""
    if s is None or s.mean is None:
        return "--"
    mean = f"{scale * s.mean:.{digits}f}"
    return mean if s.n < 2 else f"{mean} ± {scale * (s.sd or 0.0):.{digits}f}"


def _pct(s: Stat | None) -> str:
    return _stat(s, 100.0, 1)


def _row_label(r: RowSummary) -> str:
    if r.missing_groups:
        return f" (missing groups {r.missing_groups})"
    return ""


def paper_tables(report: EvaluationReport) -> dict[str, tuple[list[str], list[list[Any]]]]:
    """The paper's tables: ensemble size (success of 'none'), success and violations by
    size x quantile per (simulator, task), and every metric per row."""
    out: dict[str, tuple[list[str], list[list[Any]]]] = {}
    labels = [str(q) if q == "none" else f"θ{float(q):.2f}" for q in report.quantiles]
    index: dict[tuple[Any, ...], RowSummary] = {
        (r.simulator, r.task, r.mode, r.size, r.quantile): r for r in report.rows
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
                    for q in report.quantiles:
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
        body += _baseline_lines(report, index, metric)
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
        "quantile",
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
                r.quantile,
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


def _baseline_lines(
    report: EvaluationReport, index: dict[tuple[Any, ...], RowSummary], metric: str
) -> list[list[Any]]:
    """The matched random trigger under each θ column and the progress timeout, per size."""
    lines: list[list[Any]] = []
    for k in report.sizes:
        rnd: list[Any] = [f"random trigger M={k}"]
        prog: list[Any] = [f"progress timeout M={k}"]
        for s in report.simulators:
            for t in report.tasks:
                for i, q in enumerate(report.quantiles):
                    r = index.get((s, t, "random", k, q)) if q != "none" else None
                    rnd.append(_pct(getattr(r, metric)) if r else "")
                    p = index.get((s, t, "progress", k, None)) if i == 0 else None
                    prog.append(_pct(getattr(p, metric)) if p else "")
        for line in (rnd, prog):
            if any(c for c in line[1:]):
                lines.append(line)
    return lines


def _mean_sd(s: Stat) -> str:
    return _stat(s, 1.0, 2)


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
    """Success/violations vs quantile per (simulator, task); sigma2 traces of hybrid cells."""
    from .figures import sweep_figure, trace_figure

    for s in report.simulators:
        for t in report.tasks:
            sweep_figure(report.rows, t, s, out / f"sweep__{s}__{t}.png")
    for c in cells:
        if c.mode == "hybrid" and c.traces and c.size == max(report.sizes):
            trace_figure(
                c.traces,
                f"{c.simulator}/{c.task} M={c.size} θ{c.quantile}",
                out / f"traces__{c.cell_id}.png",
            )


def _rate(x: float | None, ci: list[float] | None = None) -> str:
    if x is None:
        return "--"
    return f"{100 * x:.1f}" + (f" [{100 * ci[0]:.0f}, {100 * ci[1]:.0f}]" if ci else "")


def detection_table(report: EvaluationReport) -> tuple[list[str], list[list[Any]]]:
    """One row per detector on the held-out test episodes (rates in %, 95 % intervals)."""
    head = [
        "simulator", "task", "size", "detector", "θ", "test (failed/ok)", "AUROC [95 %]",
        "TPR@5%FPR", "TPR@10%FPR", "TPR %", "FPR %", "precision", "F1", "F1 fire-always",
        "F1 on calibration", "lead time median s (IQR)", "pre-emptive %", "false alarms/min",
    ]  # fmt: skip
    body: list[list[Any]] = []
    for m in report.detection:
        auc = "--" if m.auroc is None else f"{m.auroc:.3f}"
        if m.auroc_ci:
            auc += f" [{m.auroc_ci[0]:.2f}, {m.auroc_ci[1]:.2f}]"
        lead = "--"
        if m.lead_time_median_s is not None and m.lead_time_iqr_s:
            lo, hi = m.lead_time_iqr_s
            lead = f"{m.lead_time_median_s:.2f} ({lo:.2f}-{hi:.2f})"
        cal = m.calibrator if m.calibrator not in (None, "kde") else ""
        body.append(
            [
                m.simulator, m.task, m.size, m.detector + (f" [{cal}]" if cal else ""),
                "--" if m.quantile is None else f"{m.quantile:.2f}",
                f"{m.n_test} ({m.n_failed}/{m.n_success})", auc,
                _rate(m.tpr_at_fpr05), _rate(m.tpr_at_fpr10), _rate(m.tpr, m.tpr_ci),
                _rate(m.fpr, m.fpr_ci), m.precision, m.f1, m.f1_fire_always, m.calibration_f1,
                lead, _rate(m.pre_emptive_fraction), m.false_alarms_per_min,
            ]
        )  # fmt: skip
    return head, body


def _points(diff: float | None, ci: list[float] | None) -> str:
    """A paired difference of rates in points with its interval, e.g. ``+2.0 [-1.3, +5.3]``."""
    if diff is None:
        return "--"
    return f"{100 * diff:+.1f}" + (f" [{100 * ci[0]:+.1f}, {100 * ci[1]:+.1f}]" if ci else "")


def trigger_table(report: EvaluationReport) -> tuple[list[str], list[list[Any]]]:
    """The shield against its matched random trigger, paired over the same seeds."""
    head = [
        "simulator", "task", "size", "θ", "episodes", "shield success %", "random success %",
        "difference (points) [95 %]", "shield violations %", "random violations %",
        "violation difference (points) [95 %]", "interventions shield / random %", "verdict",
    ]  # fmt: skip
    body: list[list[Any]] = []
    for c in report.triggers:
        body.append(
            [
                c.simulator, c.task, c.size, f"{c.quantile:.2f}", c.n_episodes,
                _rate(c.shield_success), _rate(c.random_success),
                _points(c.success_diff, c.success_diff_ci),
                _rate(c.shield_violation), _rate(c.random_violation),
                _points(c.violation_diff, c.violation_diff_ci),
                f"{100 * c.shield_intervention:.0f} / {100 * c.random_intervention:.0f}",
                c.verdict,
            ]
        )  # fmt: skip
    return head, body


def summary_markdown(report: EvaluationReport) -> str:
    """The summary box as Markdown: the headline, then every check (✗ first)."""
    lines = [report.headline, ""]
    for w in sorted(report.warnings, key=lambda w: w.ok):
        mark = "✓" if w.ok else "✗ WARNING"
        where = f" {w.where}:" if w.where else ""
        lines.append(f"- {mark} [{w.code}]{where} {w.message}")
    return "\n".join(lines) + "\n"


def write_detection_outputs(report: EvaluationReport, out: Path) -> None:
    """tables/detection, tables/triggers (Markdown and CSV) and SUMMARY.md."""
    for name, (head, body) in (
        ("detection", detection_table(report)),
        ("triggers", trigger_table(report)),
    ):
        write_text(out / "tables" / f"{name}.md", markdown_table(head, body))
        write_text(out / "tables" / f"{name}.csv", csv_table(head, body))
    write_text(out / "SUMMARY.md", summary_markdown(report))
