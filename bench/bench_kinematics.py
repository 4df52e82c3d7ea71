"""FP3 numpy kinematics throughput: batched calls vs a per-sample Python loop.

    python bench/bench_kinematics.py [--batch 1000] [--ik-batch 200] [--repeats 3]

For fk, jacobian and ik (full pose and position only, from the home pose) it prints samples per
second batched and looped, and their ratio; plus MuJoCo's own forward kinematics of the same
robot (mj_kinematics + site read, per sample) as an outside yardstick when mujoco is installed.
Timings are the best of --repeats runs.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from safechem_core.robot import kinematics as kin
from safechem_core.robot import load_description


def best_time(fn: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def row(name: str, n: int, batched_s: float, looped_s: float) -> None:
    print(
        f"{name:<22} {n / batched_s:>14,.0f} {n / looped_s:>14,.0f} {looped_s / batched_s:>9.1f}x"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--batch", type=int, default=1000)
    ap.add_argument("--ik-batch", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()

    desc = load_description()
    rng = np.random.default_rng(0)
    q = rng.uniform(desc.joint_lower, desc.joint_upper, size=(args.batch, 7))
    q_ik = q[: args.ik_batch]
    pos, quat = kin.fk(q_ik)
    kin.fk(q[:2])  # warm the cache

    print(f"{'samples/s':<22} {'batched':>14} {'per-sample':>14} {'ratio':>10}")
    row(
        f"fk (n={args.batch})",
        args.batch,
        best_time(lambda: kin.fk(q), args.repeats),
        best_time(lambda: [kin.fk(x) for x in q], args.repeats),
    )
    row(
        f"jacobian (n={args.batch})",
        args.batch,
        best_time(lambda: kin.jacobian(q), args.repeats),
        best_time(lambda: [kin.jacobian(x) for x in q], args.repeats),
    )
    for label, target_quat in (("ik pose", quat), ("ik position", None)):
        res = kin.ik(pos, target_quat)

        def looped(tq: np.ndarray | None = target_quat) -> None:
            for i in range(len(pos)):
                kin.ik(pos[i], None if tq is None else tq[i])

        row(
            f"{label} (n={args.ik_batch})",
            args.ik_batch,
            best_time(lambda tq=target_quat: kin.ik(pos, tq), args.repeats),
            best_time(looped, 1),
        )
        print(
            f"{'':<22} success {res.success.mean():.3f}, mean iterations "
            f"{res.iterations.mean():.1f}, max pos err {res.pos_err.max():.1e} m"
        )

    try:
        import mujoco
        from safechem_mujoco.robot import build_robot_spec
    except ImportError:
        return
    spec, handles = build_robot_spec()
    model = spec.compile()
    data = mujoco.MjData(model)
    qa = handles.qpos_indices(model)
    site = model.site(handles.tcp_site).id

    def mj_loop() -> None:
        for x in q:
            data.qpos[qa] = x
            mujoco.mj_kinematics(model, data)
            data.site_xpos[site].copy()

    t = best_time(mj_loop, args.repeats)
    print(
        f"{'mujoco mj_kinematics':<22} {'':>14} {args.batch / t:>14,.0f}   "
        f"(numpy batched fk is {t / best_time(lambda: kin.fk(q), args.repeats):.1f}x)"
    )


if __name__ == "__main__":
    main()
