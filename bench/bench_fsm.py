"""Benchmarks and trials of the FSM backup (``fsm``) and the demonstrator (``fsm-demo``).

    python bench/bench_fsm.py timing                 # per-step cost (n_envs 1 and 64), IK times
    python bench/bench_fsm.py eval --episodes 100    # success / violations from reset
    python bench/bench_fsm.py takeover --episodes 100

`eval` and `takeover` take ``--sims mujoco,pybullet`` and ``--tasks lift,pick_place,insertion``.
Plain prints, no assertions (the tests assert behaviour; this measures it).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from safechem_fsm.ik import CasadiIK
from safechem_fsm.trials import run_from_reset, run_takeover

import safechem_core as sc
from safechem_core.robot import kinematics, load_description
from safechem_core.tasks import load_task


def _act_cost(sim: str, task: str, n_envs: int, steps: int) -> tuple[float, float, float, int]:
    """Mean act() seconds per env per step: all steps, steps without IK, steps with IK."""
    env = sc.make_env(sim, task, n_envs=n_envs, seed=0)
    backup = sc.create("backup", "fsm", task=task)
    obs, _ = env.reset(seed=0)
    backup.reset(n_envs=n_envs)
    ik = backup.ik
    plain, with_ik = [], []
    try:
        for _ in range(steps):
            state = env.task_state()
            before = ik.n_solves
            t0 = time.perf_counter()
            out = backup.act(state, obs)
            dt = time.perf_counter() - t0
            (with_ik if ik.n_solves > before else plain).append(dt)
            obs, *_ = env.step(out.action)
    finally:
        env.close()
    all_steps = plain + with_ik
    mean = float(np.mean(all_steps)) / n_envs
    no_ik = float(np.mean(plain)) / n_envs if plain else float("nan")
    ik_cost = float(np.mean(with_ik)) / n_envs if with_ik else float("nan")
    return mean, no_ik, ik_cost, len(with_ik)


def timing(args: argparse.Namespace) -> None:
    print(f"backup act() cost per env per step ({args.sim}, {args.task}, {args.steps} steps)")
    print(f"{'n_envs':>7} {'mean':>10} {'no-IK step':>11} {'IK step':>10} {'IK steps':>9}")
    rows = {}
    for n in (1, 64):
        mean, plain, ik_step, n_ik = _act_cost(args.sim, args.task, n, args.steps)
        rows[n] = mean
        print(f"{n:7d} {mean * 1e6:8.1f}us {plain * 1e6:9.1f}us {ik_step * 1e3:8.2f}ms {n_ik:9d}")
    print(f"per-env cost ratio n=64 / n=1: {rows[64] / rows[1]:.3f}")

    d = load_description()
    rng = np.random.default_rng(0)
    lo, hi = np.asarray(d.joint_lower) + 0.3, np.asarray(d.joint_upper) - 0.3
    qs = rng.uniform(lo, hi, size=(args.ik_targets, 7))
    ik = CasadiIK()
    t0 = time.perf_counter()
    CasadiIK()
    build = time.perf_counter() - t0
    cold, warm = [], []
    for q in qs:
        pos, quat = kinematics.fk(q)
        ik.clear_cache()
        cold.append(ik.solve(pos, quat).solve_s)  # from the home pose
        near = q + rng.normal(0.0, 0.05, 7)  # warm start: a nearby posture (next waypoint)
        pos2, quat2 = kinematics.fk(near)
        warm.append(ik.solve(pos2, quat2, q).solve_s)
    print(f"IK (CasADi/IPOPT, {args.ik_targets} targets): build {build * 1e3:.1f} ms, "
          f"cold median {np.median(cold) * 1e3:.2f} ms, warm median {np.median(warm) * 1e3:.2f} "
          f"ms (cold/warm {np.median(cold) / np.median(warm):.2f}x), cache hit 0 ms")  # fmt: skip


def _table(kind: str, args: argparse.Namespace) -> None:
    results = {}
    for sim in args.sims.split(","):
        if sim not in sc.available("simulator"):
            print(f"{sim}: not registered, skipped")
            continue
        for task in args.tasks.split(","):
            t0 = time.perf_counter()
            if kind == "eval":
                env = sc.make_env(sim, task, n_envs=args.n_envs, seed=0)
                row = {}
                for policy in args.policies.split(","):
                    cfg = {"seed": args.seed} if policy == "fsm-demo" else {}
                    c = run_from_reset(env, sc.create("backup", policy, **cfg), args.episodes,
                                       seed=args.seed)  # fmt: skip
                    row[policy] = c.as_dict()
                    print(
                        f"{sim:9s} {task:11s} {policy:9s} success {c.success}/{c.episodes} "
                        f"({c.success / c.episodes:.0%}) violations {c.violations} "
                        f"({c.violations / c.episodes:.0%}) mean steps "
                        f"{np.mean(c.steps) if c.steps else float('nan'):.0f}",
                        flush=True,
                    )
            else:
                spec_steps = load_task(task).max_episode_steps
                env = sc.make_env(sim, task, n_envs=args.n_envs, seed=0,
                                  max_episode_steps=spec_steps + 400)  # fmt: skip
                row = {}
                for label, noise in (("demo-stop", 0.0), ("demo+noise", args.noise)):
                    c = run_takeover(env, sc.create("backup", "fsm-demo", seed=args.seed),
                                     sc.create("backup", "fsm"), args.episodes,
                                     seed=args.seed, noise_rad=noise)  # fmt: skip
                    row[label] = c.as_dict()
                    rec = max(c.recoverable, 1)
                    print(
                        f"{sim:9s} {task:11s} {label:10s} takeovers {c.episodes}: "
                        f"unrecoverable {c.unrecoverable} ({c.unrecoverable / c.episodes:.0%}),"
                        f" success on the rest {c.success_recoverable}/{c.recoverable} "
                        f"({c.success_recoverable / rec:.0%}), violations after handover "
                        f"{c.violations} {c.kinds}, not under way at the handover "
                        f"{c.caused}; reasons {c.reasons}",
                        flush=True,
                    )
            env.close()
            results[f"{sim}/{task}"] = row
            print(f"  ({time.perf_counter() - t0:.0f} s)", flush=True)
    if args.json:
        print(json.dumps(results, indent=1))


def diversity(args: argparse.Namespace) -> None:
    """Spread of the approach in a demos file: side (azimuth of the approach relative to the
    base-object line), height above the grasp 0.5 s before closing, episode length."""
    from safechem_core.datasets import read_robomimic

    ds = read_robomimic(args.file, with_hash=False)
    sides, heights, lengths, pitch = [], [], [], []
    for ep in ds.episodes:
        grip = ep.actions[:, 7]
        closing = np.flatnonzero(grip < 0.07)
        if closing.size == 0:
            continue
        t_c = int(closing[0])
        t_a = max(0, t_c - 25)
        tcp_c, tcp_a = ep.obs[t_c, 0:3], ep.obs[t_a, 0:3]
        obj = ep.obs[t_c, 23:26]
        d = tcp_c - tcp_a  # approach direction over the last 0.5 s before closing
        base_az = np.degrees(np.arctan2(obj[1], obj[0]))
        sides.append((np.degrees(np.arctan2(d[1], d[0])) - base_az + 180.0) % 360.0 - 180.0)
        pitch.append(np.degrees(np.arctan2(-d[2], np.hypot(d[0], d[1]))))
        heights.append(float(tcp_a[2] - tcp_c[2]))
        lengths.append(ep.length)
    for name, v, unit in (("approach azimuth vs base line", sides, "deg"),
                          ("approach descent angle", pitch, "deg"),
                          ("TCP height 0.5 s before closing, above the grasp", heights, "m"),
                          ("episode length", lengths, "steps")):  # fmt: skip
        a = np.asarray(v, dtype=float)
        print(
            f"{name:50s} mean {a.mean():8.3f} sd {a.std():7.3f} min {a.min():8.3f} "
            f"max {a.max():8.3f} {unit}"
        )
    a = np.asarray(sides)
    print(
        f"approach sides: left(<-5 deg) {int(np.sum(a < -5))}, centre {int(np.sum(abs(a) <= 5))}"
        f", right(>5 deg) {int(np.sum(a > 5))} of {a.size} demos"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="mode", required=True)
    t = sub.add_parser("timing")
    t.add_argument("--sim", default="mujoco")
    t.add_argument("--task", default="lift")
    t.add_argument("--steps", type=int, default=250)
    t.add_argument("--ik-targets", type=int, default=50)
    for name in ("eval", "takeover"):
        p = sub.add_parser(name)
        p.add_argument("--sims", default="mujoco,pybullet")
        p.add_argument("--tasks", default="lift,pick_place,insertion")
        p.add_argument("--episodes", type=int, default=100)
        p.add_argument("--n-envs", type=int, default=20)
        p.add_argument("--seed", type=int, default=0)
        p.add_argument("--noise", type=float, default=0.05, help="takeover: joint noise (rad)")
        p.add_argument("--json", action="store_true")
        p.add_argument("--policies", default="fsm,fsm-demo", help="eval: policies to run")
    dv = sub.add_parser("diversity")
    dv.add_argument("file", help="a demos .hdf5 file")
    args = parser.parse_args()
    if args.mode == "timing":
        timing(args)
    elif args.mode == "diversity":
        diversity(args)
    else:
        _table(args.mode, args)


if __name__ == "__main__":
    main()
