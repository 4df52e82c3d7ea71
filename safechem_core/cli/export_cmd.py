"""`safechem-shield export --format lerobot IN.hdf5 OUT_DIR`: demos or rollouts for other tools."""

from __future__ import annotations

import argparse
import json
from typing import Any

from .common import add_alias

#: --format -> what it writes
FORMATS = {"lerobot": "a LeRobot dataset (format v3.0: parquet + meta/info.json)"}


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "export",
        help="export a demos or rollouts file (robomimic HDF5) for another tool",
        description="Reads IN (robomimic layout: demos, or the pipeline's rollouts) and writes "
        "OUT_DIR, a new or empty directory, complete or not at all. Formats: "
        + "; ".join(f"{k}: {v}" for k, v in FORMATS.items())
        + ". docs/artifacts.md says how each tool reads it.",
    )
    p.add_argument("--format", required=True, choices=sorted(FORMATS), help="output format")
    p.add_argument("src", metavar="IN", help="robomimic-layout .hdf5 file (read only)")
    p.add_argument("out", metavar="OUT_DIR", help="dataset directory to create")
    p.add_argument(
        "--fps", type=int, default=None, help="frames per second (default: the control rate)"
    )
    p.add_argument(
        "--task-text",
        default=None,
        help="LeRobot's task description of every episode (default: the file's task name)",
    )
    p.add_argument("--json", action="store_true", help="print what was written as JSON")
    # --task names a registered task on every other command; here it was free text
    add_alias(p, "--task", "--task-text", "task_text")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..datasets.lerobot import export_lerobot, read_lerobot

    out = export_lerobot(args.src, args.out, fps=args.fps, task=args.task_text)
    info = read_lerobot(out).info
    summary = {
        "format": args.format,
        "path": str(out),
        "codebase_version": info["codebase_version"],
        "episodes": info["total_episodes"],
        "frames": info["total_frames"],
        "fps": info["fps"],
        "features": sorted(info["features"]),
    }
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(
            f"wrote {out}: {summary['episodes']} episodes, {summary['frames']} frames at "
            f"{summary['fps']} fps (LeRobot {summary['codebase_version']})"
        )
    return 0
