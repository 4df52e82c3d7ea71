"""MuJoCo task env speed: control steps per second vs raw `mj_step` x substeps, same model.

    python bench/bench_mujoco.py [--task lift] [--seconds 2]

For n_envs = 1 and 16 it prints env control steps per second (summed over envs) and the raw
physics rate on the very same compiled model and data (`mj_step(m, d, nstep=substeps)` per
env, the same controls), and their ratio (target >= 0.5). Rates are the best of several
interleaved bursts, because the machine is shared. It also times `mujoco.batch.Batch`
(MuJoCo's threaded batch stepper) on the same model as an alternative to the list of MjData.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import safechem_core
from safechem_core.layout import JOINT_POS


def _best_rates(fns: dict[str, object], seconds: float, rounds: int = 7) -> dict[str, float]:
    """Calls per second of each function: best of `rounds` interleaved bursts (the machine is
    shared, so load changes during a run; interleaving and best-of keep the ratio fair)."""
    best = {k: 0.0 for k in fns}
    burst = seconds / rounds / len(fns)
    for fn in fns.values():
        for _ in range(5):
            fn()  # type: ignore[operator]
    for _ in range(rounds):
        for name, fn in fns.items():
            n, t0 = 0, time.perf_counter()
            while time.perf_counter() - t0 < burst:
                for _ in range(5):
                    fn()  # type: ignore[operator]
                n += 5
            best[name] = max(best[name], n / (time.perf_counter() - t0))
    return best


def bench(task: str, n_envs: int, seconds: float) -> dict[str, float]:
    import mujoco

    env = safechem_core.make_env("mujoco", task, n_envs=n_envs, seed=0)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    # a gentle random walk around the start pose: the arm moves, the glassware rests
    action = np.c_[obs[:, JOINT_POS], np.full(n_envs, 0.08)]

    def env_step() -> None:
        action[:, :7] += rng.normal(0.0, 0.002, size=(n_envs, 7))
        env.step(action)

    m, datas, substeps = env.model, env.datas, env.substeps  # type: ignore[attr-defined]

    def raw_step() -> None:
        for d in datas:
            mujoco.mj_step(m, d, nstep=substeps)

    rates = _best_rates({"env": env_step, "raw": raw_step}, seconds)
    out = {k: v * n_envs for k, v in rates.items()}
    out["ratio"] = out["env"] / out["raw"]
    try:
        from mujoco import batch as mj_batch

        for nthread in (1, 2):
            b = mj_batch.Batch(m, nsim=n_envs, nthread=nthread)
            rate = _best_rates({"b": lambda b=b: b.step(nstep=substeps)}, seconds / 2)["b"]
            out[f"batch_t{nthread}"] = rate * n_envs
    except Exception as exc:  # the batch API is new in MuJoCo 4
        print(f"  (mujoco.batch unavailable: {exc})")
    env.close()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="lift")
    parser.add_argument("--seconds", type=float, default=4.0)
    args = parser.parse_args()
    import mujoco

    print(f"MuJoCo {mujoco.__version__}, task {args.task}, 0.002 s x 10 substeps per control step")
    print(
        f"{'n_envs':>6} {'env steps/s':>12} {'raw steps/s':>12} {'ratio':>6} "
        f"{'Batch 1 thr':>12} {'Batch 2 thr':>12}"
    )
    for n in (1, 16):
        r = bench(args.task, n, args.seconds)
        print(
            f"{n:>6} {r['env']:>12.0f} {r['raw']:>12.0f} {r['ratio']:>6.2f} "
            f"{r.get('batch_t1', float('nan')):>12.0f} {r.get('batch_t2', float('nan')):>12.0f}"
        )


if __name__ == "__main__":
    main()
