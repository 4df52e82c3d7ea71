"""`safechem-shield collect-demos` (formerly `demos`, still accepted): collect scripted
demonstrations into a robomimic HDF5 file."""

from __future__ import annotations

import argparse
import json
from typing import Any

from pydantic import Field

from ..demos import DEFAULT_HOLD_STEPS
from ..errors import ConfigError
from ..schemas import StrictModel, validate_model
from .common import add_alias, add_json_flag, add_progress_flags, emit_json, names, show_progress
from .config_flags import apply_sets, read_config_file


class DemosSettings(StrictModel):
    """What `demos` collects: the keys of its ``--config`` file and ``--set`` (each flag sets
    the field of the same meaning; `sim_config` has no flag)."""

    simulator: str = Field(description="one simulator, e.g. mujoco (flag: --sims)")
    task: str = Field(description="one task, e.g. lift (flag: --tasks)")
    n_demos: int = Field(description="successful demonstrations to write (flag: --demos)")
    seed: int = Field(0, description="collection seed")
    workers: int = Field(1, description="worker processes")
    n_envs: int = Field(8, description="environments per worker")
    policy: str = Field("fsm-demo", description="registered backup used as demonstrator")
    policy_config: dict[str, Any] = Field(default_factory=dict, description="its config")
    sim_config: dict[str, Any] = Field(default_factory=dict, description="the simulator's")
    max_attempts: int | None = Field(
        None, description="give up after this many episodes (None: 4 * n_demos + 2 * n_envs)"
    )
    hold_steps: int = Field(
        DEFAULT_HOLD_STEPS,
        description="steps recorded past each success, holding at the goal (the demos end at "
        "rest, as the library's and the demo's do)",
    )


def _help(field: str) -> str:
    """A field's description and its default, for the flag that sets it."""
    info = DemosSettings.model_fields[field]
    default = "" if info.is_required() or info.default is None else f" (default: {info.default})"
    return f"{(info.description or '').split(' (flag:')[0]}{default}"


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "collect-demos",
        aliases=["demos"],  # deprecated: too close to `demo`, the whole pipeline
        help="run the scripted demonstrator and write its successful episodes (robomimic HDF5)",
        description="Runs a demonstrator policy (default the scripted 'fsm-demo') for seeded "
        "episodes, keeps the first N successes in episode order and writes them atomically in "
        "robomimic's layout. The same --seed and --demos give the same file whatever --workers. "
        "Settings: the defaults, then --config, then the flags, then --set.",
    )
    p.add_argument("--sims", default=None, help="the simulator (one): mujoco or pybullet")
    p.add_argument("--tasks", default=None, help="the task (one): lift, pick_place or insertion")
    p.add_argument("--demos", type=int, default=None, help=_help("n_demos"))
    p.add_argument("--out", required=True, help="the .hdf5 file to write")
    p.add_argument("--seed", type=int, default=None, help=_help("seed"))
    p.add_argument("--workers", type=int, default=None, help=_help("workers"))
    p.add_argument("--n-envs", type=int, default=None, help=_help("n_envs"))
    p.add_argument("--policy", default=None, help=_help("policy"))
    p.add_argument(
        "--policy-config", default=None, help="JSON config of the policy, e.g. '{\"seed\": 3}'"
    )
    p.add_argument("--max-attempts", type=int, default=None, help=_help("max_attempts"))
    p.add_argument("--hold-steps", type=int, default=None, help=_help("hold_steps"))
    p.add_argument(
        "--config",
        default=None,
        help="JSON or YAML file of DemosSettings fields (simulator, task, n_demos, seed, "
        "policy_config, sim_config, ...)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=None,
        metavar="KEY=VALUE",
        help="override a field by its dotted path (repeatable, applied last), e.g. "
        "policy_config.seed=3",
    )
    add_progress_flags(p)
    add_json_flag(p, "what was written")
    add_alias(p, "--sim", "--sims", "sims")
    add_alias(p, "--task", "--tasks", "tasks")
    add_alias(p, "-n", "--demos", "demos", type=int)
    p.set_defaults(func=run)


def _one(value: str, flag: str) -> str:
    """demos writes one file: exactly one simulator / task."""
    given = names(value)
    if len(given) != 1:
        example = "--sims mujoco" if flag == "sims" else "--tasks lift"
        what = "simulator" if flag == "sims" else "task"
        raise ConfigError(
            f"demos needs exactly one {what} (it writes one file), got --{flag} "
            f"{value!r}. Fix: e.g. {example}; run demos once per {what} for several."
        )
    return given[0]


def settings(args: argparse.Namespace) -> DemosSettings:
    """The defaults, then --config, then the flags given, then --set; validated."""
    data: dict[str, Any] = read_config_file(args.config) if args.config else {}
    flags = {
        "simulator": _one(args.sims, "sims") if args.sims is not None else None,
        "task": _one(args.tasks, "tasks") if args.tasks is not None else None,
        "n_demos": args.demos,
        "seed": args.seed,
        "workers": args.workers,
        "n_envs": args.n_envs,
        "policy": args.policy,
        "policy_config": _policy_config(args.policy_config),
        "max_attempts": args.max_attempts,
        "hold_steps": args.hold_steps,
    }
    data.update({k: v for k, v in flags.items() if v is not None})
    apply_sets(data, args.set, example="--set policy_config.seed=3")
    for field, fix in (
        ("simulator", "--sims mujoco"),
        ("task", "--tasks lift"),
        ("n_demos", "--demos N, the successful demonstrations to write"),
    ):
        if data.get(field) is None:
            raise ConfigError(f"demos needs a {field}. Fix: {fix} (or {field!r} in --config).")
    source = f"demos settings (--config {args.config} and the flags)" if args.config else None
    cfg: DemosSettings = validate_model(DemosSettings, data, source=source or "demos settings")
    return cfg


def _policy_config(text: str | None) -> dict[str, Any] | None:
    if text is None:
        return None
    try:
        policy_config = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(
            f"--policy-config {text!r} is not JSON ({exc.msg}). Fix: pass an "
            "object such as '{\"seed\": 3}'."
        ) from None
    if not isinstance(policy_config, dict):
        raise ConfigError(f"--policy-config must be a JSON object, got {text!r}")
    return policy_config


def run(args: argparse.Namespace) -> int:
    from ..atomic import check_output_file
    from ..datasets import MAX_DEMOS
    from ..demos import collect_demos

    cfg = settings(args)
    if cfg.n_demos < 1:
        raise ConfigError(
            f"--demos {cfg.n_demos}: ask for at least one demonstration. Fix: --demos 1 or more."
        )
    if cfg.n_demos > MAX_DEMOS:
        raise ConfigError(
            f"--demos {cfg.n_demos} exceeds the bound {MAX_DEMOS} (the demos are held in "
            f"memory until written). Fix: pass --demos {MAX_DEMOS} or less, or collect several "
            "files."
        )
    check_output_file(args.out)  # a device, a directory or a read-only place fails now
    report = collect_demos(
        cfg.simulator,
        cfg.task,
        cfg.n_demos,
        args.out,
        seed=cfg.seed,
        n_envs=cfg.n_envs,
        workers=cfg.workers,
        policy=cfg.policy,
        policy_config=cfg.policy_config,
        sim_config=cfg.sim_config,
        max_attempts=cfg.max_attempts,
        hold_steps=cfg.hold_steps,
        progress=show_progress(args),
    )
    if args.json:
        emit_json({
            "path": str(report.path) if report.path else None, "simulator": cfg.simulator,
            "task": cfg.task, "n_demos": report.n_demos, "n_attempts": report.n_attempts,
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
