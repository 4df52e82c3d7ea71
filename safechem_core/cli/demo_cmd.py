"""`safechem-shield demo`: demos -> train -> rollouts -> calibrate -> evaluate -> report."""

from __future__ import annotations

import argparse
from typing import Any, get_args

from ..datasets import MAX_DEMOS
from ..ensemble.config import Precision
from ..errors import ConfigError
from .common import (
    add_alias,
    add_json_flag,
    add_progress_flags,
    emit_json,
    names,
    run_summary,
    say_for,
    show_progress,
)
from .exit_codes import EXIT_INCOMPLETE, EXIT_OK


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "demo",
        help="the whole pipeline on built-in defaults into one run directory",
        description="Real components (default: lift in MuJoCo): scripted demos, a quick "
        "ensemble, rollouts, calibration grid, shielded sweep, HTML report, then the success "
        "/ violation tables. --sims toy runs the same chain on the physics-free toy "
        "components (the demos and training steps are replaced by the 'toy-risky' "
        "estimator) in seconds; toy cannot be mixed with real simulators.",
    )
    p.add_argument(
        "--sims",
        default="mujoco",
        help="simulators, one or comma-separated (real components), or 'toy' alone for the "
        "physics-free chain",
    )
    p.add_argument("--tasks", default="lift", help="tasks, comma-separated (real components)")
    p.add_argument("--out", default=None, help="run directory (default: runs/<timestamp>)")
    p.add_argument(
        "--demos",
        type=int,
        default=None,
        help="scripted demos per task (default: the preset's: quick 450, cpu 900, paper 4000)",
    )
    p.add_argument("--preset", default="quick", help="training preset: quick, cpu or paper")
    p.add_argument(
        "--precision",
        choices=get_args(Precision),
        default="float32",
        help="the ensemble's inference precision (float32 is exact; bfloat16 and int8 "
        "are faster: docs/results/ensemble.md)",
    )
    p.add_argument("--members", type=int, default=None, help="ensemble size M (the preset's)")
    p.add_argument("--epochs", type=int, default=None, help="training epochs (the preset's)")
    p.add_argument(
        "--select-episodes",
        type=int,
        default=0,
        help="choose the checkpoint among the training's snapshots by this many validation "
        "rollouts of the ensemble alone (0: keep the final weights)",
    )
    p.add_argument(
        "--rollout-episodes", type=int, default=None, help="rollouts per size (demo: 50, toy 60)"
    )
    p.add_argument("--sizes", default=None, help="sweep sizes (demo: 1,5)")
    p.add_argument(
        "--quantiles",
        dest="sweep_quantiles",
        metavar="QUANTILES",
        default=None,
        help="the sweep's quantiles q (rows at θ_q), or none (demo: none,0.9,0.95,0.99)",
    )
    p.add_argument("--groups", type=int, default=None, help="seed groups (demo: 2)")
    p.add_argument("--episodes", type=int, default=None, help="episodes per group (demo: 20)")
    p.add_argument("--n-envs", type=int, default=None, help="envs stepped together (demo: 16)")
    p.add_argument("--max-steps", type=int, default=None, help="episode step limit (the task's)")
    p.add_argument(
        "--executor", choices=["local", "ray"], default=None, help="where work runs (demo: local)"
    )
    p.add_argument("--address", default=None, help="Ray cluster address")
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="local worker processes for the demonstrations and the evaluation cells, 0: in "
        "this process (demo: one a CPU core, at most 4; toy: 0)",
    )
    add_progress_flags(p)
    add_json_flag(p, "the run's paths and evaluation report")
    from .config_flags import add_component_flags

    add_component_flags(p)
    add_alias(p, "--sim", "--sims", "sims")
    add_alias(p, "--rollouts", "--rollout-episodes", "rollout_episodes", type=int)
    # renamed: the values are quantile levels, not thresholds (those are the θ they select)
    add_alias(p, "--thresholds", "--quantiles", "sweep_quantiles", help=argparse.SUPPRESS)
    p.set_defaults(func=run)


def _sims(text: str) -> list[str]:
    """--sims: real simulators, or ``toy`` alone (exit 2 when mixed or empty)."""
    sims = names(text)
    if not sims or ("toy" in sims and sims != ["toy"]):
        raise ConfigError(
            f"demo --sims {text!r}: 'toy' runs the physics-free chain on its own and cannot be "
            "mixed with real simulators. Fix: --sims toy, or e.g. --sims mujoco,pybullet."
        )
    return sims


def run(args: argparse.Namespace) -> int:
    from ..pipeline.demo import (
        DemoSizes,
        demo_dir,
        make_demos_and_train,
        real_config,
        run_demo,
        summary_table,
        toy_config,
    )
    from ..pipeline.rollouts import check_counts
    from .config_flags import config_from_args

    if args.demos is not None and args.demos > MAX_DEMOS:
        raise ConfigError(
            f"--demos {args.demos} exceeds the bound {MAX_DEMOS} (the demos are held in "
            f"memory until written). Fix: pass --demos {MAX_DEMOS} or less."
        )
    if args.demos is not None and args.demos < 1:  # refused before the run directory exists
        raise ConfigError(f"--demos {args.demos}: ask for at least one. Fix: --demos 1 or more.")
    rd = demo_dir(args.out)
    if args.select_episodes < 0:
        raise ConfigError(
            f"--select-episodes {args.select_episodes}: must be >= 0. Fix: 0 (off) or e.g. 48."
        )
    sizes = DemoSizes(
        demos=args.demos,
        members=args.members,
        epochs=args.epochs,
        preset=args.preset,
        select_episodes=args.select_episodes,
    )
    before = None
    sims = _sims(args.sims)
    say, progress = say_for(args), show_progress(args)
    if sims == ["toy"] and args.select_episodes:
        raise ConfigError(
            f"--select-episodes {args.select_episodes} with --sims toy: the toy chain trains "
            "nothing, so there are no checkpoints to select. Fix: drop --select-episodes, or "
            "run a real simulator (--sims mujoco)."
        )
    if sims == ["toy"]:
        base = toy_config()
    else:
        tasks = names(args.tasks)
        base = real_config(rd, sims, tasks, sizes, args.precision)

        def before() -> None:  # runs inside run_demo, once `cfg` below is made
            reading = cfg.estimator.config  # selection reads candidates as the pipeline will
            # the demos in as many local workers as the cells (--workers 0: in this process)
            workers = max(1, cfg.executor.workers)
            make_demos_and_train(rd, sims[0], tasks, sizes, say, progress, reading, workers)

    ns = argparse.Namespace(
        rollout_episodes=args.rollout_episodes,
        sizes=args.sizes,
        sweep_quantiles=args.sweep_quantiles,
        groups=args.groups,
        episodes=args.episodes,
        n_envs=args.n_envs,
        max_steps=args.max_steps,
        executor=args.executor,
        address=args.address,
        workers=args.workers,
        config=args.config,
        set=args.set,
        calibrator=args.calibrator,
        calibrator_config=args.calibrator_config,
        switcher=args.switcher,
        switcher_config=args.switcher_config,
    )
    cfg = config_from_args(ns, base)
    check_counts(cfg)
    with rd.session():  # checked and locked before the demos and the training start
        report = run_demo(
            rd, cfg, say=say, progress=progress, force_progress=progress, before=before
        )
        if args.json:
            emit_json(run_summary(rd, report))
        else:
            print(summary_table(rd))
    return EXIT_OK if report.complete else EXIT_INCOMPLETE
