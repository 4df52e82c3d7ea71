"""Soak: 10^6 Shield steps with random injected faults; no crash, memory flat, latency reported.

    python bench/soak_shield.py [--steps 1000000] [--n-envs 1] [--fault-rate 0.001]

Faults drawn per step (seeded): the estimator raises, returns NaN, returns the wrong shape, the
observation has NaN, the backup raises. Episodes reset every `--episode` steps, so every fault
type is met again and again from a clean episode. Prints p50 / p99 / max step latency and the
resident memory at the start and the end (and the peak of Python allocations in between).
"""

from __future__ import annotations

import argparse
import gc
import os
import resource
import sys
import time
import tracemalloc

import numpy as np

import safechem_core
from safechem_core.interfaces import BackupOutput, EstimatorOutput, TaskState
from safechem_core.schemas import Thresholds
from safechem_core.shield import Shield
from safechem_core.testing.doubles import ToyBackup, ToyEstimator, ToyTaskEnv

FAULTS = ("estimator_raises", "estimator_nan", "estimator_shape", "obs_nan", "backup_raises")


class Injector:
    """Decides, per step, which fault (if any) to inject; seeded."""

    def __init__(self, rate: float, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        self.rate = rate
        self.current: str | None = None
        self.counts = dict.fromkeys(FAULTS, 0)

    def draw(self) -> None:
        self.current = None
        if self.rng.random() < self.rate:
            self.current = FAULTS[int(self.rng.integers(len(FAULTS)))]
            self.counts[self.current] += 1


class SoakEstimator(ToyEstimator):
    def __init__(self, inj: Injector) -> None:
        super().__init__(5)
        self.inj = inj

    def predict(self, obs: np.ndarray) -> EstimatorOutput:
        out = super().predict(obs)
        if self.inj.current == "estimator_raises":
            raise RuntimeError("injected")
        if self.inj.current == "estimator_nan":
            return EstimatorOutput(out.action * np.nan, out.sigma2, out.member_actions)
        if self.inj.current == "estimator_shape":
            return EstimatorOutput(out.action[:, :3], out.sigma2, out.member_actions)
        return out


class SoakBackup(ToyBackup):
    def __init__(self, inj: Injector) -> None:
        super().__init__()
        self.inj = inj

    def act(
        self, state: TaskState, obs: np.ndarray, mask: np.ndarray | None = None
    ) -> BackupOutput:
        if self.inj.current == "backup_raises":
            raise RuntimeError("injected")
        return super().act(state, obs, mask)


def rss_mib() -> float:
    try:
        with open(f"/proc/{os.getpid()}/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except OSError:  # not Linux: peak RSS is the best we have
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=1_000_000)
    ap.add_argument("--n-envs", type=int, default=1)
    ap.add_argument("--fault-rate", type=float, default=0.001)
    ap.add_argument("--episode", type=int, default=200, help="steps between resets")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    import logging

    logging.getLogger("safechem.shield").setLevel(logging.CRITICAL)  # faults are expected here
    inj = Injector(args.fault_rate, args.seed)
    thr = Thresholds(
        quantiles=[0.95],
        components=list(range(7)),
        theta=[[1e-4] * 7],
        bandwidths=[1e-5] * 7,
        n_samples=[100] * 7,
    )
    switcher = safechem_core.create("switcher", "peak-window")
    shield = Shield(SoakEstimator(inj), switcher, SoakBackup(inj), thr)
    env = ToyTaskEnv(args.n_envs, seed=args.seed, max_steps=args.episode + 1)
    lat = np.empty(args.steps, dtype=np.float64)
    lat.fill(0.0)  # touch every page now, so the RSS figures measure the shield, not this array
    sources = {"learned": 0, "backup": 0, "hold": 0}
    obs, _ = env.reset(seed=args.seed)
    shield.reset(args.n_envs)
    gc.collect()
    rss0 = rss_mib()
    tracemalloc.start()
    t_start = time.perf_counter()
    rss_mid = rss0
    for t in range(args.steps):
        if t and t % args.episode == 0:
            obs, _ = env.reset()
            shield.reset(mask=np.ones(args.n_envs, dtype=bool))
        inj.draw()
        o = obs
        if inj.current == "obs_nan":
            o = obs.copy()
            o[0, 5] = np.nan
        t0 = time.perf_counter()
        action, info = shield.step(o, env.task_state())
        lat[t] = time.perf_counter() - t0
        for s in info.source:
            sources[s] += 1
        obs, *_ = env.step(action)
        if t == args.steps // 10:
            rss_mid = rss_mib()  # after warm-up: allocator pools, caches
    wall = time.perf_counter() - t_start
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    gc.collect()
    rss1 = rss_mib()
    p50, p99 = np.percentile(lat, [50, 99]) * 1e3
    print(
        f"shield soak: {args.steps:,} steps, n_envs={args.n_envs}, fault rate {args.fault_rate}"
        f" per step, wall {wall:.1f} s ({args.steps / wall:,.0f} steps/s incl. the toy env)"
    )
    print(f"  injected: {inj.counts}")
    print(f"  controller steps: {sources}")
    print(f"  step latency: p50 {p50:.3f} ms  p99 {p99:.3f} ms  max {lat.max() * 1e3:.3f} ms")
    print(
        f"  memory (RSS): start {rss0:.1f} MiB, after 10% {rss_mid:.1f} MiB, end {rss1:.1f} MiB;"
        f" peak traced Python allocations {peak / 2**20:.2f} MiB"
    )
    print(f"  crashed: no (every fault handled; load average {os.getloadavg()[0]:.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
