"""Cross-simulator comparison: one ensemble and one simulator's thresholds, run everywhere.

The thresholds (and window / n_peaks) calibrated in `source` are used unchanged in every
simulator of the comparison (our stand-in for the paper's zero-shot sim-to-real step); the
result is the sweep side by side per simulator with the differences to the source.
"""

from __future__ import annotations

from typing import Any

from ..atomic import write_json, write_text
from ..errors import ConfigError
from .config import ComparisonReport, ComparisonRow, PipelineConfig, RowSummary
from .evaluate import run_sweep
from .outputs import _pct
from .run_dir import RunDir
from .stages import thresholds_of
from .tables import csv_table, markdown_table


def run_compare(
    run: RunDir, cfg: PipelineConfig, source: str, simulators: list[str], progress: Any = None
) -> ComparisonReport:
    """Evaluate in `simulators` with `source`'s thresholds; write RUN/compare/."""
    if source not in simulators:
        simulators = [source, *simulators]
    # a size whose calibration failed (calibration_error.txt) is reported n/c, not an error
    missing = [
        str(p) for p in thresholds_of(run, cfg, source).values()
        if not p.exists() and not (p.parent / "calibration_error.txt").exists()
    ]  # fmt: skip
    if missing:
        raise ConfigError(
            f"no thresholds calibrated in {source!r}: {missing[0]} is missing. Fix: run "
            f"`safechem-shield rollouts` and `calibrate --grid` with --sims {source} first."
        )
    ccfg = cfg.model_copy(update={"simulators": simulators})
    ccfg = PipelineConfig.model_validate(ccfg.model_dump(mode="json"))
    # cells that do not depend on the thresholds' simulator (ensemble alone, backup, and every
    # cell in `source` itself) are the evaluation's own when their specs match: reused
    sweep = run_sweep(
        ccfg,
        thresholds_of(run, ccfg, source),
        run.compare,
        progress=progress,
        reuse=[run.evaluation / "cells"],
    )
    index: dict[tuple[Any, ...], dict[str, RowSummary | None]] = {}
    for r in sweep.rows:
        key = (r.task, r.mode, r.size, r.quantile)
        index.setdefault(key, {s: None for s in simulators})[r.simulator] = r
    rows = []
    for (task, mode, size, q), by in index.items():
        src = by.get(source)
        others = [by[s] for s in simulators if s != source and by.get(s) is not None]
        tgt = others[0] if others else None

        def diff(
            metric: str, src: RowSummary | None = src, tgt: RowSummary | None = tgt
        ) -> float | None:
            if src is None or tgt is None:
                return None
            a, b = getattr(src, metric).mean, getattr(tgt, metric).mean
            return None if a is None or b is None else b - a

        rows.append(
            ComparisonRow(
                task=task,
                mode=mode,
                size=size,
                quantile=q,
                by_simulator=by,
                success_diff=diff("success_rate"),
                violation_diff=diff("violation_rate"),
            )
        )
    report = ComparisonReport(
        source_simulator=source, simulators=simulators, rows=rows,
        uncalibrated=sweep.uncalibrated, complete=sweep.complete,
    )  # fmt: skip
    write_json(run.compare / "comparison.json", report.model_dump(mode="json"))
    head, body = comparison_table(report)
    note = "".join(f"\n- not run (no thresholds in {source}): {r}" for r in report.uncalibrated)
    text = markdown_table(head, body) + note + ("\n" if note else "")
    write_text(run.compare / "comparison.md", text)
    write_text(run.compare / "comparison.csv", csv_table(head, body))
    return report


def comparison_table(report: ComparisonReport) -> tuple[list[str], list[list[Any]]]:
    """Success and violations per simulator side by side, with target - source differences."""
    sims = report.simulators
    head = ["task", "mode", "size", "quantile"]
    head += [f"success {s}" for s in sims] + [f"violations {s}" for s in sims]
    head += ["Δ success (pp)", "Δ violations (pp)"]
    body = []
    for r in report.rows:
        line: list[Any] = [r.task, r.mode, r.size, r.quantile]
        rs = [r.by_simulator.get(s) for s in sims]
        line += [_pct(x.success_rate) if x is not None else "--" for x in rs]
        line += [_pct(x.violation_rate) if x is not None else "--" for x in rs]
        line += [
            None if r.success_diff is None else round(100 * r.success_diff, 1),
            None if r.violation_diff is None else round(100 * r.violation_diff, 1),
        ]
        body.append(line)
    return head, body
