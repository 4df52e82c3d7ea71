"""Episodes per minute of the shielded evaluation at n_envs = 1, 16, 64, and where the time goes.

    python bench/bench_pipeline.py                       # toy components
    python bench/bench_pipeline.py --run RUN --sim mujoco --task lift   # a demo run's ensemble

With --run, the estimator, backup and thresholds (largest calibrated size) come from the run
directory; without, the toy components. Parts: estimator (the ensemble's predict), backup
(its act), shield (the rest of Shield.step: switcher, checks), physics (env.step), other
(resets, bookkeeping). A plain script; it prints, it asserts nothing.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

from safechem_core.pipeline.components import make_backup, make_env, make_estimator, make_switcher
from safechem_core.pipeline.config import PipelineConfig
from safechem_core.pipeline.run_dir import RunDir
from safechem_core.pipeline.runner import ShieldPolicy, Timings, run_episodes
from safechem_core.schemas import Thresholds
from safechem_core.shield import Shield


class TimedBackup:
    """Wraps a backup controller and accumulates the wall time of `act`."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.seconds = 0.0

    def reset(self, n_envs: int | None = None, mask: np.ndarray | None = None) -> None:
        self.inner.reset(n_envs=n_envs, mask=mask)

    def act(self, state: Any, obs: np.ndarray, mask: np.ndarray | None = None) -> Any:
        t0 = time.perf_counter()
        out = self.inner.act(state, obs, mask)
        self.seconds += time.perf_counter() - t0
        return out


def bench(
    cfg: PipelineConfig,
    sim: str,
    task: str,
    size: int,
    th: Thresholds | None,
    n_envs: int,
    episodes: int,
) -> dict[str, float]:
    env = make_env(cfg, sim, task, n_envs)
    est = make_estimator(cfg, sim, task, size)
    backup = TimedBackup(make_backup(cfg, sim, task))
    switcher = make_switcher(
        cfg, {"window": th.window or 10, "n_peaks": th.n_peaks or 8} if th else None
    )
    q = cfg.grid.quantile
    shield = Shield(est, switcher, backup, th, quantile=q)  # type: ignore[arg-type]
    tm = Timings()
    seeds = list(range(10_000, 10_000 + episodes))
    t0 = time.perf_counter()
    res = run_episodes(env, ShieldPolicy(shield), seeds, timings=tm)
    wall = time.perf_counter() - t0
    env.close()
    shield_s = tm.policy_s - tm.estimator_s - backup.seconds
    return {
        "n_envs": n_envs,
        "episodes": len(res),
        "wall_s": wall,
        "eps_per_min": 60.0 * len(res) / wall,
        "estimator": tm.estimator_s,
        "backup": backup.seconds,
        "shield": shield_s,
        "physics": tm.physics_s,
        "other": wall - tm.policy_s - tm.physics_s,
        "success": float(np.mean([r.success for r in res])),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--run", default=None, help="a run directory (else toy components)")
    ap.add_argument("--sim", default=None)
    ap.add_argument("--task", default=None)
    ap.add_argument("--n-envs", default="1,16,64")
    ap.add_argument("--episodes", type=int, default=None, help="per n_envs (default 128)")
    args = ap.parse_args()
    if args.run:
        run = RunDir(args.run)
        cfg = run.config()
        sim = args.sim or cfg.simulators[0]
        task = args.task or cfg.tasks[0]
        size = max(cfg.calibration_sizes())
        path = run.thresholds(sim, task, size)
        # no thresholds (nothing to calibrate on): the Shield runs without switching
        th: Thresholds | None = Thresholds.load(path) if path.exists() else None
    else:
        cfg = PipelineConfig()
        sim, task, size = "toy", "toy", 5
        import tempfile
        from pathlib import Path

        from safechem_core.pipeline.calibrate import calibrate_rollouts
        from safechem_core.pipeline.rollouts import collect_rollouts

        tmp = Path(tempfile.mkdtemp())
        ro = collect_rollouts(cfg, sim, task, size, tmp / "ro.hdf5")
        calibrate_rollouts(cfg, ro, tmp / "cal", figure=False)
        th = Thresholds.load(tmp / "cal" / "thresholds.json")
    parts = ("estimator", "backup", "shield", "physics", "other")
    how = f"θ{cfg.grid.quantile}" if th is not None else "no thresholds: never switches"
    print(f"shielded evaluation, {sim}/{task}, M={size}, {how}")
    print(
        f"{'n_envs':>6} {'episodes':>8} {'wall s':>8} {'eps/min':>9} {'vs n=1':>7} "
        + " ".join(f"{p + ' %':>11}" for p in parts)
        + f" {'success':>8}"
    )
    base = None
    for n in (int(v) for v in args.n_envs.split(",")):
        episodes = args.episodes or 128
        r = bench(cfg, sim, task, size, th, n, max(episodes, n))
        base = base or r["eps_per_min"]
        share = " ".join(f"{100 * r[p] / r['wall_s']:>11.1f}" for p in parts)
        print(
            f"{n:>6} {r['episodes']:>8} {r['wall_s']:>8.2f} {r['eps_per_min']:>9.1f} "
            f"{r['eps_per_min'] / base:>6.1f}x {share} {r['success']:>8.2f}"
        )


if __name__ == "__main__":
    main()
