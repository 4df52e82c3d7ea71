"""`safechem-shield report RUN`: one static, offline HTML page of a run."""

from __future__ import annotations

import argparse
from typing import Any


def add_parser(sub: Any) -> None:
    p = sub.add_parser("report", help="write RUN/report.html (every table and figure, offline)")
    p.add_argument("run_dir")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..pipeline.report import build_report
    from ..pipeline.run_dir import RunDir

    rd = RunDir(args.run_dir)
    rd.config()  # a clear error when this is not a run directory
    with rd.session(create=False):
        print(f"wrote {build_report(rd)}")
    return 0
