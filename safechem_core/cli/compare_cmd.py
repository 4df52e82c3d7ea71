"""`safechem-shield compare RUN --source mujoco --sims mujoco,pybullet`."""

from __future__ import annotations

import argparse
from typing import Any

from .exit_codes import EXIT_INCOMPLETE, EXIT_OK


def add_parser(sub: Any) -> None:
    from .common import add_json_flag, add_progress_flags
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
    add_progress_flags(p)
    add_json_flag(p, "the comparison report")
    add_config_flags(p, components=False)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..pipeline.compare import run_compare
    from ..pipeline.evaluate import cell_specs
    from ..pipeline.progress_bar import Bar
    from ..pipeline.rollouts import check_counts
    from ..pipeline.run_dir import RunDir
    from ..pipeline.stages import thresholds_of
    from .common import emit_json, names, show_progress
    from .config_flags import FIXED_AFTER_CALIBRATION, config_from_args

    rd = RunDir(args.run_dir)
    cfg = config_from_args(args, rd.config(), keep=FIXED_AFTER_CALIBRATION)
    check_counts(cfg)
    sims = names(args.sims)
    progress = show_progress(args)
    with rd.session(create=False):
        every = sims if args.source in sims else [args.source, *sims]
        ccfg = cfg.model_copy(update={"simulators": every})
        n_cells = len(cell_specs(ccfg, thresholds_of(rd, ccfg, args.source)))
        bar = Bar(n_cells, "compare", progress, force=progress)
        report = run_compare(rd, cfg, args.source, sims, progress=bar)
        bar.close()
    if args.json:
        emit_json({"run_dir": str(rd.root), "compare": str(rd.compare),
                   "report": report.model_dump(mode="json")})  # fmt: skip
        return EXIT_OK if report.complete else EXIT_INCOMPLETE
    print((rd.compare / "comparison.md").read_text(encoding="utf-8"))
    return EXIT_OK if report.complete else EXIT_INCOMPLETE
