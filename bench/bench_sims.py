"""MuJoCo and PyBullet task envs side by side: control steps per second vs each engine's raw rate.

    python bench/bench_sims.py [--task lift] [--seconds 2] [--sims mujoco,pybullet]

For n_envs = 1 and 16 it prints, per simulator, env control steps per second (summed over
envs), the engine's raw rate on the very same scenes (MuJoCo: ``mj_step(m, d, nstep=substeps)``
per MjData; PyBullet: ``stepSimulation`` x substeps per client, and the gravity-compensated
``PybulletRobot.step``), and env / raw. The ratio is what the SDK costs on top of the physics
(reads, monitor, obs). It then measures PyBullet's layout choice: n robots + scenes in n DIRECT
clients (what the env does) against the same bodies in one client, raw physics only.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

import safechem_core
from safechem_core.layout import JOINT_POS


def per_second(fn: Callable[[], object], seconds: float) -> float:
    """Calls of `fn` per second over about `seconds` (after 3 warm-up calls)."""
    for _ in range(3):
        fn()
    calls, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds:
        fn()
        calls += 1
    return calls / elapsed


def bench_env(sim: str, task: str, n_envs: int, seconds: float) -> dict[str, float]:
    env = safechem_core.make_env(sim, task, n_envs=n_envs, seed=0)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    # a gentle random walk around the start pose: the arm moves, the glassware rests
    action = np.c_[obs[:, JOINT_POS], np.full(n_envs, 0.08)]

    def env_step() -> None:
        action[:, :7] += rng.normal(0.0, 0.002, size=(n_envs, 7))
        env.step(action)

    out = {"env": per_second(env_step, seconds) * n_envs}
    n_sub = env.substeps  # type: ignore[attr-defined]
    if sim == "mujoco":
        import mujoco

        m, datas = env.model, env.datas  # type: ignore[attr-defined]

        def raw() -> None:
            for d in datas:
                mujoco.mj_step(m, d, nstep=n_sub)

        out["raw"] = per_second(raw, seconds) * n_envs
    else:
        import pybullet as p

        scenes = env.scenes  # type: ignore[attr-defined]

        def raw() -> None:
            for sc in scenes:
                for _ in range(n_sub):
                    p.stepSimulation(physicsClientId=sc.client_id)

        def raw_gc() -> None:
            for sc in scenes:
                sc.robot.step(n_sub)

        out["raw"] = per_second(raw, seconds) * n_envs
        out["raw_gc"] = per_second(raw_gc, seconds) * n_envs
    out["substeps"] = n_sub
    env.close()
    return out


def bench_layout(task: str, n: int, seconds: float) -> tuple[float, float]:
    """Raw control steps/s of n envs: n clients vs one client with the scenes 3 m apart."""
    import pybullet as p
    from safechem_pybullet.config import PybulletConfig
    from safechem_pybullet.robot import connect_direct, load_fp3
    from safechem_pybullet.scene import build_scene

    from safechem_core.tasks import load_task

    spec = load_task(task)
    cfg = PybulletConfig(task=task)
    many = [build_scene(spec, timestep_s=cfg.timestep_s) for _ in range(n)]
    one = connect_direct()
    p.setTimeStep(cfg.timestep_s, physicsClientId=one)
    p.setPhysicsEngineParameter(deterministicOverlappingPairs=1, physicsClientId=one)
    obj = spec.object
    col = p.createCollisionShape(p.GEOM_CYLINDER, radius=obj.radius_m, height=obj.height_m,
                                 physicsClientId=one)  # fmt: skip
    stand = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.075, 0.075, 0.05],
                                   physicsClientId=one)  # fmt: skip
    for k in range(n):
        x = 3.0 * k
        load_fp3(one, base_pos=(x, 0.0, 0.0))
        p.createMultiBody(0.0, stand, basePosition=[x + 0.55, 0, 0.05], physicsClientId=one)
        p.createMultiBody(obj.mass_kg, col, basePosition=[x + 0.55, 0, 0.1 + obj.height_m / 2],
                          physicsClientId=one)  # fmt: skip
    sub = cfg.substeps

    def step_many() -> None:
        for sc in many:
            for _ in range(sub):
                p.stepSimulation(physicsClientId=sc.client_id)

    def step_one() -> None:
        for _ in range(sub):
            p.stepSimulation(physicsClientId=one)

    rates = (per_second(step_many, seconds) * n, per_second(step_one, seconds) * n)
    for sc in many:
        p.disconnect(physicsClientId=sc.client_id)
    p.disconnect(physicsClientId=one)
    return rates


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="lift")
    parser.add_argument("--seconds", type=float, default=2.0)
    parser.add_argument("--sims", default="mujoco,pybullet")
    args = parser.parse_args()
    sims = args.sims.split(",")
    print(f"task {args.task}; control steps per second summed over envs (50 Hz control)")
    print(
        f"{'sim':>9} {'n_envs':>6} {'substeps':>8} {'env steps/s':>12} {'raw steps/s':>12} "
        f"{'env/raw':>7} {'raw+gravcomp':>12} {'env/raw+gc':>10}"
    )
    for n in (1, 16):
        for sim in sims:
            r = bench_env(sim, args.task, n, args.seconds)
            gc = r.get("raw_gc", float("nan"))
            print(
                f"{sim:>9} {n:>6} {r['substeps']:>8.0f} {r['env']:>12.0f} {r['raw']:>12.0f} "
                f"{r['env'] / r['raw']:>7.2f} {gc:>12.0f} {r['env'] / gc:>10.2f}"
            )
    if "pybullet" in sims:
        print("\nPyBullet layout, raw physics only (control steps/s summed over envs):")
        for n in (1, 16):
            many, one = bench_layout(args.task, n, args.seconds)
            print(f"  n={n:>2}: {n} DIRECT clients {many:>8.0f}   one client {one:>8.0f}"
                  f"   one/many {one / many:.2f}")  # fmt: skip


if __name__ == "__main__":
    main()
