"""`safechem-shield demos`: collect scripted demonstrations into a robomimic HDF5 file."""

from __future__ import annotations

import argparse
import json
from typing import Any


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "demos",
        help="run the scripted demonstrator and write its successful episodes (robomimic HDF5)",
        description="Runs a demonstrator policy (default the scripted 'fsm-demo') for seeded "
        "episodes, keeps the first N successes in episode order and writes them atomically in "
        "robomimic's layout. The same --seed and -n give the same file whatever --workers.",
    )
    p.add_argument("--sim", required=True, help="simulator: mujoco or pybullet")
    p.add_argument("--task", required=True, help="task: lift, pick_place or insertion")
    p.add_argument("-n", type=int, required=True, help="successful demonstrations to write")
    p.add_argument("--out", required=True, help="the .hdf5 file to write")
    p.add_argument("--seed", type=int, default=0, help="collection seed (default 0)")
    p.add_argument("--workers", type=int, default=1, help="worker processes (default 1)")
    p.add_argument("--n-envs", type=int, default=8, help="environments per worker (default 8)")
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
        help="keep recording this many steps past each success, holding at the goal (default "
        f"{DEFAULT_HOLD_STEPS}: the demos end at rest, as the library's and the demo's do)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..atomic import check_output_file
    from ..datasets import MAX_DEMOS
    from ..demos import collect_demos
    from ..errors import ConfigError

    if args.n > MAX_DEMOS:
        raise ConfigError(
            f"-n {args.n} exceeds the bound {MAX_DEMOS} (the demos are held in memory until "
            f"written). Fix: pass -n {MAX_DEMOS} or less, or collect several files."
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
        args.sim,
        args.task,
        args.n,
        args.out,
        seed=args.seed,
        n_envs=args.n_envs,
        workers=args.workers,
        policy=args.policy,
        policy_config=policy_config,
        max_attempts=args.max_attempts,
        hold_steps=args.hold_steps,
        progress=not args.no_progress,
    )
    print(
        f"wrote {report.n_demos} demos to {report.path} ({report.n_attempts} attempts, "
        f"{report.success_rate:.0%} success, {report.n_violations} safety violations, "
        f"mean {report.mean_length:.0f} steps, {report.seconds:.1f} s)"
    )
    return 0
