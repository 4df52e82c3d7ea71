"""`safechem-shield select`: keep the checkpoint that succeeds most in validation rollouts.

    safechem-shield train --dataset demos.hdf5 --preset cpu --set snapshot_every=30 --out e.pt
    safechem-shield select e.pt --sims mujoco --tasks lift --episodes 48 --out e.best.pt

One CHECKPOINT: its training's snapshots (``<stem>.snapshots/``) and itself are the
candidates; several: exactly those. Selection: `safechem_core.pipeline.selection`.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any, get_args

from ..ensemble.config import Precision
from ..errors import ConfigError
from .common import add_json_flag, emit_json, names, say_for


def add_parser(sub: Any) -> None:
    from ..pipeline.selection import DEFAULT_SEED

    p = sub.add_parser(
        "select",
        help="choose among checkpoints by the ensemble's success in validation rollouts",
        description="Roll each candidate's ensemble out alone on the same validation seeds and "
        "copy the one with the most successes (ties: fewer violations, then the later "
        "candidate) to --out, with <out stem>.selection.json beside it. Keep the validation "
        "seeds apart from the calibration and test seeds.",
    )
    p.add_argument("checkpoints", nargs="+", type=Path, metavar="CHECKPOINT", help="candidates")
    p.add_argument("--sims", default="mujoco", help="the simulator of the rollouts (one)")
    p.add_argument("--tasks", required=True, help="the task of the rollouts (one)")
    p.add_argument("--episodes", type=int, default=48, help="validation episodes per candidate")
    p.add_argument("--seed", type=int, default=DEFAULT_SEED, help="episode i uses seed + i")
    p.add_argument("--n-envs", type=int, default=16, help="envs stepped together")
    p.add_argument("--out", required=True, type=Path, help="where the chosen checkpoint goes")
    p.add_argument(
        "--gripper-vote",
        type=float,
        metavar="M",
        help="read the gripper as the members' vote at this width, as the pipeline will "
        "(the estimator's gripper_vote_m); default: their mean width",
    )
    p.add_argument(
        "--precision",
        default="float32",
        choices=get_args(Precision),
        help="the ensemble's precision, as the pipeline will run it (the estimator's precision)",
    )
    add_json_flag(p, "every candidate's score and the choice")
    p.set_defaults(func=run)


def _one(value: str, flag: str) -> str:
    given = names(value)
    if len(given) != 1:
        raise ConfigError(
            f"{flag} {value!r}: select scores on one simulator and one task. Fix: run it once "
            f"per name, e.g. {flag} {given[0] if given else 'lift'}."
        )
    return given[0]


def run(args: argparse.Namespace) -> int:
    from ..atomic import check_output_file
    from ..errors import require
    from ..pipeline.selection import (
        candidates_of,
        require_checkpoint,
        select_by_rollouts,
        write_selection,
    )

    simulator, task = _one(args.sims, "--sims"), _one(args.tasks, "--tasks")
    require("torch", "torch")
    if len(args.checkpoints) == 1:
        candidates = candidates_of(args.checkpoints[0])
    else:
        candidates = [require_checkpoint(c) for c in args.checkpoints]
    check_output_file(args.out, inputs=candidates)  # before any rollout
    say = say_for(args)
    say(f"scoring {len(candidates)} candidates on {args.episodes} {simulator}/{task} episodes")
    selection = select_by_rollouts(
        candidates,
        simulator,
        task,
        episodes=args.episodes,
        seed=args.seed,
        n_envs=args.n_envs,
        reading={"gripper_vote_m": args.gripper_vote, "precision": args.precision},
    )
    out = write_selection(selection, args.out)
    if args.json:
        emit_json({**selection.as_dict(), "out": str(out)})
        return 0
    for s in selection.scores:
        mark = "*" if s is selection.chosen else " "
        print(f"{mark} {s.path}: {s.successes}/{s.episodes} successes, {s.violations} violations")
    print(f"wrote {out} (a copy of {selection.chosen.path}) and its .selection.json")
    return 0
