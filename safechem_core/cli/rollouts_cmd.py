"""`safechem-shield rollouts --out RUN`: the ensemble alone, recorded for calibration."""

from __future__ import annotations

import argparse
from typing import Any


def add_parser(sub: Any) -> None:
    from .common import add_json_flag, add_progress_flags
    from .config_flags import add_config_flags

    p = sub.add_parser(
        "rollouts",
        help="record the ensemble acting alone (per size, task, simulator) into a run directory",
        description="N seeded episodes per task, simulator and ensemble size (M >= 2), all "
        "envs stepped together; writes RUN/rollouts/<sim>/<task>/m<k>.hdf5 (robomimic layout "
        "+ sigma2, member_actions, outcome attrs) and RUN/config.json. Up-to-date files are "
        "skipped.",
    )
    p.add_argument("--out", required=True, help="run directory")
    add_progress_flags(p)
    add_json_flag(p, "the rollouts files of the run")
    add_config_flags(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ..pipeline.progress_bar import Bar
    from ..pipeline.rollouts import check_counts
    from ..pipeline.run_dir import RunDir
    from ..pipeline.stages import stage_rollouts
    from .common import emit_json, say_for, show_progress
    from .config_flags import config_from_args

    rd = RunDir(Path(args.out))
    base = rd.config() if rd.config_path.exists() and not args.config else None
    cfg = config_from_args(args, base)
    check_counts(cfg)
    with rd.session():  # the lock, and the output checked before any episode runs
        rd.write_config(cfg)
        n = len(cfg.simulators) * len(cfg.tasks) * len(cfg.calibration_sizes())
        progress = show_progress(args)
        bar = Bar(n * cfg.rollouts.shards, "rollouts", progress, force=progress)
        stage_rollouts(rd, cfg, say_for(args), bar)
        bar.close()
    if args.json:
        files = [
            str(rd.rollouts(sim, task, k))
            for sim in cfg.simulators
            for task in cfg.tasks
            for k in cfg.calibration_sizes()
        ]
        emit_json({"run_dir": str(rd.root), "rollouts": files})
    return 0
