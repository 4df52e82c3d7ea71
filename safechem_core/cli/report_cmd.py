"""`safechem-shield report RUN`: one static, offline HTML page of a run."""

from __future__ import annotations

import argparse
from typing import Any


def add_parser(sub: Any) -> None:
    from .common import add_json_flag

    p = sub.add_parser(
        "report",
        help="write RUN/report.html (every table and figure, offline)",
        description="Builds RUN/report.html from what the run directory holds; the run's own "
        "config.json says what it was (this command takes no --config: it runs nothing).",
    )
    p.add_argument("run_dir", help="run directory")
    add_json_flag(p, "the page written")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..pipeline.report import build_report
    from ..pipeline.run_dir import RunDir

    rd = RunDir(args.run_dir)
    rd.config()  # a clear error when this is not a run directory
    with rd.session(create=False):
        page = build_report(rd)
    if args.json:
        from .common import emit_json

        emit_json({"run_dir": str(rd.root), "report_html": str(page)})
    else:
        print(f"wrote {page}")
    return 0
