"""The pipeline's stages on a run directory: rollouts -> calibrate -> evaluate (resumable)."""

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
from .rollouts import collect_rollouts, rollouts_current, rollouts_hash
from .run_dir import RunDir

Say = Callable[[str], None]


def _quiet(_: str) -> None:
    pass


def input_files(cfg: PipelineConfig) -> list[Path]:
    """Files the components read (e.g. checkpoints): every config string naming a file."""
    refs = [cfg.estimator, cfg.backup, *cfg.backup_by_simulator.values()]
    out = []
    for sim in cfg.simulators:
        for task in cfg.tasks:
            for ref in refs:
                for value in ref.resolved(task, sim).values():
                    if isinstance(value, str) and Path(value).is_file():
                        out.append(Path(value))
    return sorted(set(out))


def stage_rollouts(
    run: RunDir, cfg: PipelineConfig, say: Say = _quiet, progress: Any = None
) -> list[Path]:
    """Rollouts of every calibrated size (M >= 2) per simulator and task; skips current files."""
    t0 = time.perf_counter()
    paths = []
    for sim in cfg.simulators:
        for task in cfg.tasks:
            for k in cfg.calibration_sizes():
                path = run.rollouts(sim, task, k)
                if rollouts_current(path, rollouts_hash(cfg, sim, task, k)):
                    say(f"rollouts {sim}/{task} M={k}: up to date ({path})")
                else:
                    collect_rollouts(cfg, sim, task, k, path, progress=progress)
                    say(
                        f"rollouts {sim}/{task} M={k}: {cfg.rollouts.n_episodes} episodes -> {path}"
                    )
                paths.append(path)
    run.record_stage("rollouts", paths, time.perf_counter() - t0, inputs=input_files(cfg))
    return paths


def stage_calibrate(
    run: RunDir, cfg: PipelineConfig, say: Say = _quiet, simulators: list[str] | None = None
) -> list[CalibrationReport]:
    """KDE thresholds + grid per rollouts file of the run."""
    t0 = time.perf_counter()
    reports, files = [], []
    for sim in simulators or cfg.simulators:
        for task in cfg.tasks:
            for k in cfg.calibration_sizes():
                out = run.calibration(sim, task, k)
                try:
                    rep = calibrate_rollouts(cfg, run.rollouts(sim, task, k), out, run.root)
                except CalibrationError as exc:
                    # no thresholds for this size: its hybrid rows are reported as n/c
                    (out / "thresholds.json").unlink(missing_ok=True)
                    write_text(out / "calibration_error.txt", f"{exc}\n")
                    say(f"NOT calibrated {sim}/{task} M={k}: {exc}")
                    continue
                (out / "calibration_error.txt").unlink(missing_ok=True)
                reports.append(rep)
                files += [
                    out / n
                    for n in (
                        "thresholds.json",
                        "grid.csv",
                        "grid.md",
                        "calibration.json",
                        "density.png",
                    )
                ]
                say(
                    f"calibrated {sim}/{task} M={k}: {rep.n_success} ok / {rep.n_failed} "
                    f"failed; window={rep.window} n_peaks={rep.n_peaks} F1={rep.chosen_f1:.3f}"
                )
    run.record_stage("calibrate", files, time.perf_counter() - t0)
    return reports


def thresholds_of(
    run: RunDir, cfg: PipelineConfig, source_simulator: str | None = None
) -> ThresholdsSource:
    """(sim, task, size) -> thresholds file; with `source_simulator`, that one's for all."""
    out: ThresholdsSource = {}
    for sim in cfg.simulators:
        for task in cfg.tasks:
            for k in cfg.calibration_sizes():
                out[(sim, task, k)] = run.thresholds(source_simulator or sim, task, k)
    return out


def stage_evaluate(
    run: RunDir, cfg: PipelineConfig, say: Say = _quiet, progress: Any = None
) -> EvaluationReport:
    """The sweep into RUN/evaluation (resumes from existing cell files)."""
    t0 = time.perf_counter()
    report = run_sweep(
        cfg, thresholds_of(run, cfg), run.evaluation, progress=progress, rollouts_of=run.rollouts
    )
    files = sorted(p for p in run.evaluation.rglob("*") if p.is_file())
    run.record_stage("evaluate", files, time.perf_counter() - t0, inputs=input_files(cfg))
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
