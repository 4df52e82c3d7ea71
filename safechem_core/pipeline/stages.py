"""The pipeline's stages on a run directory: rollouts -> calibrate -> evaluate (resumable).

Each stage reads the run's plan (`RunDir.plan`: the config resolved once, `pipeline/plan.py`)
and passes its entries down; none resolves the config again.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..atomic import write_text
from ..errors import CalibrationError
from .calibrate import calibrate_rollouts
from .config import CalibrationReport, EvaluationReport, PipelineConfig
from .evaluate import ThresholdsSource, run_sweep
from .plan import input_files as input_files  # re-exported: it was defined here
from .rollouts import collect_rollouts, rollouts_current
from .run_dir import RunDir

Say = Callable[[str], None]


def _quiet(_: str) -> None:
    pass


def stage_rollouts(
    run: RunDir, cfg: PipelineConfig, say: Say = _quiet, progress: Any = None
) -> list[Path]:
    """Rollouts of every calibrated size (M >= 2) per simulator and task; skips current files."""
    t0 = time.perf_counter()
    plan = run.plan(cfg)
    paths = []
    for sp in plan.calibrated():
        sim, task, k = sp.simulator, sp.task, sp.size
        path = sp.files().rollouts
        if rollouts_current(path, str(sp.rollouts_hash)):
            say(f"rollouts {sim}/{task} M={k}: up to date ({path})")
        else:
            env = plan.task(sim, task).env
            collect_rollouts(cfg, sim, task, k, path, progress=progress, plan=sp, env=env)
            say(f"rollouts {sim}/{task} M={k}: {cfg.rollouts.n_episodes} episodes -> {path}")
        paths.append(path)
    run.record_stage("rollouts", paths, time.perf_counter() - t0, inputs=plan.inputs)
    return paths


#: what calibration writes per size (the manifest's artifacts)
CALIBRATION_FILES = ("thresholds.json", "grid.csv", "grid.md", "calibration.json", "density.png")


def stage_calibrate(
    run: RunDir, cfg: PipelineConfig, say: Say = _quiet, simulators: list[str] | None = None
) -> list[CalibrationReport]:
    """KDE thresholds + grid per rollouts file of the run."""
    t0 = time.perf_counter()
    plan = run.plan(cfg)
    reports, files = [], []
    for sp in plan.calibrated(simulators):
        sim, task, k = sp.simulator, sp.task, sp.size
        out = sp.files().calibration
        try:
            rep = calibrate_rollouts(cfg, sp.files().rollouts, out, run.root, plan=plan)
        except CalibrationError as exc:
            # no thresholds for this size: its hybrid rows are reported as n/c
            (out / "thresholds.json").unlink(missing_ok=True)
            write_text(out / "calibration_error.txt", f"{exc}\n")
            say(f"NOT calibrated {sim}/{task} M={k}: {exc}")
            continue
        (out / "calibration_error.txt").unlink(missing_ok=True)
        reports.append(rep)
        files += [out / n for n in CALIBRATION_FILES]
        say(
            f"calibrated {sim}/{task} M={k}: {rep.n_success} ok / {rep.n_failed} "
            f"failed; window={rep.window} n_peaks={rep.n_peaks} F1={rep.chosen_f1:.3f}"
        )
    run.record_stage("calibrate", files, time.perf_counter() - t0)
    return reports


def thresholds_of(
    run: RunDir, cfg: PipelineConfig, source_simulator: str | None = None
) -> ThresholdsSource:
    """(sim, task, size) -> thresholds file; with `source_simulator`, that one's for all.

    Without a source, the run's plan's paths; with one (a comparison's config, which is not
    the run's and resolves no component here), the source's files by the run's layout."""
    if source_simulator is None:
        plan = run.plan(cfg)
        return {(sp.simulator, sp.task, sp.size): sp.files().thresholds for sp in plan.calibrated()}
    return {
        (sim, task, k): run.thresholds(source_simulator, task, k)
        for sim in cfg.simulators
        for task in cfg.tasks
        for k in cfg.calibration_sizes()
    }


def stage_evaluate(
    run: RunDir, cfg: PipelineConfig, say: Say = _quiet, progress: Any = None
) -> EvaluationReport:
    """The sweep into RUN/evaluation (resumes from existing cell files)."""
    t0 = time.perf_counter()
    plan = run.plan(cfg)
    report = run_sweep(
        cfg,
        thresholds_of(run, cfg),
        run.evaluation,
        progress=progress,
        rollouts_of=run.rollouts,
        plan=plan,
    )
    files = sorted(p for p in run.evaluation.rglob("*") if p.is_file())
    run.record_stage("evaluate", files, time.perf_counter() - t0, inputs=plan.inputs)
    if report.missing_cells:
        errors_file = run.evaluation / "errors.json"
        reasons: list[str] = []
        if errors_file.exists():
            errors = json.loads(errors_file.read_text())
            reasons = sorted({str(errors[c]) for c in report.missing_cells if c in errors})
        why = "".join(f"\n  cause: {r}" for r in reasons[:3])
        say(
            f"evaluation INCOMPLETE: {len(report.missing_cells)} cell(s) have no result: "
            f"{report.missing_cells[:5]}; rerun the same command to resume{why}"
        )
    return report
