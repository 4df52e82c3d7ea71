"""`safechem-shield demos`: collect scripted demonstrations into a robomimic HDF5 file."""

from __future__ import annotations

import argparse
import json
from typing import Any

from ..errors import ConfigError
from .common import add_alias, add_json_flag, add_progress_flags, emit_json, names, show_progress


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "demos",
        help="run the scripted demonstrator and write its successful episodes (robomimic HDF5)",
        description="Runs a demonstrator policy (default the scripted 'fsm-demo') for seeded "
        "episodes, keeps the first N successes in episode order and writes them atomically in "
        "robomimic's layout. The same --seed and --demos give the same file whatever --workers.",
    )
    p.add_argument("--sims", default=None, help="the simulator (one): mujoco or pybullet")
    p.add_argument("--tasks", default=None, help="the task (one): lift, pick_place or insertion")
    p.add_argument("--demos", type=int, default=None, help="successful demonstrations to write")
    p.add_argument("--out", required=True, help="the .hdf5 file to write")
    p.add_argument("--seed", type=int, default=0, help="collection seed")
    p.add_argument("--workers", type=int, default=1, help="worker processes")
    p.add_argument("--n-envs", type=int, default=8, help="environments per worker")
    p.add_argument("--policy", default="fsm-demo", help="registered backup used as demonstrator")
    p.add_argument(
        "--policy-config", default="{}", help="JSON config of the policy, e.g. '{\"seed\": 3}'"
    )
    p.add_argument("--max-attempts", type=int, default=None, help="give up after this many")
    from ..demos import DEFAULT_HOLD_STEPS

    p.add_argument(
        "--hold-steps",
        type=int,
        default=DEFAULT_HOLD_STEPS,
        help="keep recording this many steps past each success, holding at the goal (the "
        "demos end at rest, as the library's and the demo's do)",
    )
    add_progress_flags(p)
    add_json_flag(p, "what was written")
    add_alias(p, "--sim", "--sims", "sims")
    add_alias(p, "--task", "--tasks", "tasks")
    add_alias(p, "-n", "--demos", "demos", type=int)
    p.set_defaults(func=run)


def _one(args: argparse.Namespace, flag: str) -> str:
    """demos writes one file: exactly one simulator / task."""
    value = getattr(args, flag)
    given = names(value)
    if len(given) != 1:
        example = "--sims mujoco" if flag == "sims" else "--tasks lift"
        what = "simulator" if flag == "sims" else "task"
        raise ConfigError(
            f"demos needs exactly one {what} (it writes one file), got --{flag} "
            f"{value!r}. Fix: e.g. {example}; run demos once per {what} for several."
        )
    return given[0]


def run(args: argparse.Namespace) -> int:
    from ..atomic import check_output_file
    from ..datasets import MAX_DEMOS
    from ..demos import collect_demos

    sim, task = _one(args, "sims"), _one(args, "tasks")
    if args.demos is None:
        raise ConfigError("demos needs --demos N, the successful demonstrations to write.")
    if args.demos > MAX_DEMOS:
        raise ConfigError(
            f"--demos {args.demos} exceeds the bound {MAX_DEMOS} (the demos are held in memory "
            f"until written). Fix: pass --demos {MAX_DEMOS} or less, or collect several files."
        )
    check_output_file(args.out)  # a device, a directory or a read-only place fails now

    try:
        policy_config = json.loads(args.policy_config)
    except json.JSONDecodeError as exc:
        raise ConfigError(
            f"--policy-config {args.policy_config!r} is not JSON ({exc.msg}). Fix: pass an "
            "object such as '{\"seed\": 3}'."
        ) from None
    if not isinstance(policy_config, dict):
        raise ConfigError(f"--policy-config must be a JSON object, got {args.policy_config!r}")
    report = collect_demos(
        sim,
        task,
        args.demos,
        args.out,
        seed=args.seed,
        n_envs=args.n_envs,
        workers=args.workers,
        policy=args.policy,
        policy_config=policy_config,
        max_attempts=args.max_attempts,
        hold_steps=args.hold_steps,
        progress=show_progress(args),
    )
    if args.json:
        emit_json({
            "path": str(report.path) if report.path else None, "simulator": sim, "task": task,
            "n_demos": report.n_demos, "n_attempts": report.n_attempts,
            "success_rate": report.success_rate, "n_violations": report.n_violations,
            "mean_length": report.mean_length, "seconds": report.seconds,
        })  # fmt: skip
        return 0
    print(
        f"wrote {report.n_demos} demos to {report.path} ({report.n_attempts} attempts, "
        f"{report.success_rate:.0%} success, {report.n_violations} safety violations, "
        f"mean {report.mean_length:.0f} steps, {report.seconds:.1f} s)"
    )
    return 0
