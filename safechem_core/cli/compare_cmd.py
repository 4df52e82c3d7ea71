"""`safechem-shield compare RUN --source mujoco --sims mujoco,pybullet`."""

from __future__ import annotations

import argparse
from typing import Any

from .exit_codes import EXIT_INCOMPLETE, EXIT_OK


def add_parser(sub: Any) -> None:
    from .config_flags import add_config_flags

    p = sub.add_parser(
        "compare",
        help="the same ensemble and thresholds evaluated in several simulators, side by side",
        description="Evaluates the run's ensemble with the thresholds calibrated in --source "
        "in every simulator of --sims; writes RUN/compare/ (comparison.json|md|csv).",
    )
    p.add_argument("run_dir")
    p.add_argument("--source", required=True, help="simulator the thresholds come from")
    p.add_argument("--sims", required=True, help="simulators to evaluate in, comma-separated")
    p.add_argument("--no-progress", action="store_true")
    add_config_flags(p, components=False)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..pipeline.compare import run_compare
    from ..pipeline.rollouts import check_counts
    from ..pipeline.run_dir import RunDir
    from .config_flags import config_from_args

    rd = RunDir(args.run_dir)
    cfg = config_from_args(args, rd.config())
    check_counts(cfg)
    sims = [s.strip() for s in args.sims.split(",") if s.strip()]
    with rd.session(create=False):
        report = run_compare(rd, cfg, args.source, sims)
    print((rd.compare / "comparison.md").read_text(encoding="utf-8"))
    return EXIT_OK if report.complete else EXIT_INCOMPLETE
