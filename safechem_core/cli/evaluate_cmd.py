"""`safechem-shield evaluate RUN`: the shielded sweep (size x quantile x task x simulator)."""

from __future__ import annotations

import argparse
from typing import Any

from .exit_codes import EXIT_INCOMPLETE, EXIT_OK


def add_parser(sub: Any) -> None:
    from .common import add_json_flag, add_progress_flags
    from .config_flags import add_config_flags

    p = sub.add_parser(
        "evaluate",
        help="the shielded evaluation sweep of a calibrated run directory",
        description="Per cell (simulator, task, size, quantile none/θq, seed group): success, "
        "safety violations (by kind), interventions, switch step, completion time; mean ± sd "
        "over groups, plus the backup-only baseline. Writes RUN/evaluation/ (report.json, "
        "tables/*.md|csv, figures/). Resumes: cells with a current result file are skipped; "
        "cells that cannot be run are listed (exit status 3).",
    )
    p.add_argument("run_dir", help="run directory (after rollouts and calibrate --grid)")
    add_progress_flags(p)
    add_json_flag(p, "the evaluation report")
    add_config_flags(p, components=False)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..pipeline.evaluate import cell_specs
    from ..pipeline.progress_bar import Bar
    from ..pipeline.rollouts import check_counts
    from ..pipeline.run_dir import RunDir
    from ..pipeline.stages import stage_evaluate, thresholds_of
    from .common import emit_json, run_summary, say_for, show_progress
    from .config_flags import FIXED_AFTER_CALIBRATION, config_from_args

    rd = RunDir(args.run_dir)
    cfg = config_from_args(args, rd.config(), keep=FIXED_AFTER_CALIBRATION)
    check_counts(cfg)
    say, progress = say_for(args), show_progress(args)
    with rd.session(create=False):
        rd.write_config(cfg, say)  # a changed config is kept beside, and said
        n_cells = len(cell_specs(cfg, thresholds_of(rd, cfg), plan=rd.plan(cfg)))
        bar = Bar(n_cells, "evaluate", progress, force=progress)
        report = stage_evaluate(rd, cfg, say, bar)
        bar.close()
    if args.json:
        emit_json(run_summary(rd, report))
        return EXIT_OK if report.complete else EXIT_INCOMPLETE
    print((rd.evaluation / "tables" / "success.md").read_text(encoding="utf-8"))
    print((rd.evaluation / "tables" / "violations.md").read_text(encoding="utf-8"))
    return EXIT_OK if report.complete else EXIT_INCOMPLETE
