"""`safechem-shield demo`: demos -> train -> rollouts -> calibrate -> evaluate -> report."""

from __future__ import annotations

import argparse
from typing import Any, get_args

from ..datasets import MAX_DEMOS
from ..ensemble.config import Precision
from ..errors import ConfigError
from .exit_codes import EXIT_INCOMPLETE, EXIT_OK


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "demo",
        help="the whole pipeline on built-in defaults into one run directory",
        description="Real components (default: lift in MuJoCo): scripted demos, a quick "
        "ensemble, rollouts, calibration grid, shielded sweep, HTML report, then the success "
        "/ violation tables. --sim toy runs the same chain on the toy components (the demos "
        "and training steps are replaced by the 'toy-risky' estimator) in seconds.",
    )
    p.add_argument("--sim", default=None, help="'toy' for the toy components")
    p.add_argument("--sims", default="mujoco", help="simulators (real components)")
    p.add_argument("--tasks", default="lift", help="tasks (real components)")
    p.add_argument("--out", default=None, help="run directory (default runs/<timestamp>)")
    p.add_argument("--demos", type=int, default=450, help="scripted demos per task")
    p.add_argument(
        "--preset", default="quick", help="training preset: quick (default), cpu or paper"
    )
    p.add_argument(
        "--precision",
        choices=get_args(Precision),
        default="float32",
        help="the ensemble's inference precision (default float32, exact; bfloat16 and int8 "
        "are faster: docs/results/ensemble.md)",
    )
    p.add_argument("--members", type=int, default=None, help="ensemble size M (preset's)")
    p.add_argument("--epochs", type=int, default=None, help="training epochs (preset's)")
    p.add_argument("--rollouts", type=int, default=None, help="rollouts per size")
    p.add_argument("--sizes", default=None, help="sweep sizes (default 1,5)")
    p.add_argument("--thresholds", default=None, help="default none,0.9,0.95,0.99")
    p.add_argument("--groups", type=int, default=None, help="seed groups (default 2)")
    p.add_argument("--episodes", type=int, default=None, help="episodes per group (20)")
    p.add_argument("--n-envs", type=int, default=None)
    p.add_argument("--max-steps", type=int, default=None)
    p.add_argument("--executor", choices=["local", "ray"], default=None)
    p.add_argument("--address", default=None)
    p.add_argument("--workers", type=int, default=None, help="local workers (default 0)")
    p.add_argument("--no-progress", action="store_true")
    from .config_flags import add_component_flags

    add_component_flags(p)
    p.set_defaults(func=run)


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

    if args.demos > MAX_DEMOS:
        raise ConfigError(
            f"--demos {args.demos} exceeds the bound {MAX_DEMOS} (the demos are held in "
            f"memory until written). Fix: pass --demos {MAX_DEMOS} or less."
        )
    rd = demo_dir(args.out)
    sizes = DemoSizes(
        demos=args.demos, members=args.members, epochs=args.epochs, preset=args.preset
    )
    before = None
    if args.sim == "toy":
        base = toy_config()
    else:
        sims = [s for s in args.sims.split(",") if s] if args.sim is None else [args.sim]
        tasks = [t for t in args.tasks.split(",") if t]
        base = real_config(rd, sims, tasks, sizes, args.precision)

        def before() -> None:
            make_demos_and_train(rd, sims[0], tasks, sizes, print, not args.no_progress)

    ns = argparse.Namespace(
        rollout_episodes=args.rollouts,
        sizes=args.sizes,
        thresholds=args.thresholds,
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
        report = run_demo(rd, cfg, progress=not args.no_progress, before=before)
        print(summary_table(rd))
    return EXIT_OK if report.complete else EXIT_INCOMPLETE
