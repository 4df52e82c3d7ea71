"""Decision cost per step of `PeakWindowSwitcher` (ring buffer) vs a naive window rescan.

    python bench/bench_switcher.py [--steps 2000] [--window 10]

Both compute the same counts / flags / switch (checked); the naive version keeps the whole
history and re-counts the last window + 1 steps every step (vectorised over envs and
components, so the comparison is about the algorithm, not Python loops). The naive version skips
all input validation, which dominates the switcher's cost at n_envs = 1.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from safechem_core.switching import PeakWindowSwitcher


class NaiveRescan:
    """D[i, t] recomputed from the stored history at every step."""

    def __init__(self, window: int, n_peaks: int, min_components: int) -> None:
        self.window, self.n_peaks, self.min_components = window, n_peaks, min_components

    def reset(self, n_envs: int, n_steps: int, n_comp: int) -> None:
        self.hist = np.zeros((n_steps, n_envs, n_comp))
        self.t = 0
        self.switched = np.zeros(n_envs, dtype=bool)

    def update(self, sigma2: np.ndarray, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self.hist[self.t] = sigma2
        lo = max(0, self.t - self.window)
        counts = (~(self.hist[lo : self.t + 1] < theta)).sum(axis=0)
        flagged = counts >= self.n_peaks
        self.switched |= flagged.sum(axis=1) >= self.min_components
        self.t += 1
        return counts, self.switched.copy()


def bench(n_envs: int, n_steps: int, window: int, n_comp: int = 7) -> tuple[float, float]:
    rng = np.random.default_rng(n_envs)
    theta = np.full(n_comp, 1.0)
    # ~12 % of steps above theta: switches happen, but not at once
    seq = rng.exponential(0.47, size=(n_steps, n_envs, n_comp))
    sw = PeakWindowSwitcher(window=window, n_peaks=8, min_components=3)
    naive = NaiveRescan(window, 8, 3)
    sw.reset(n_envs)
    naive.reset(n_envs, n_steps, n_comp)
    for t in range(min(50, n_steps)):  # correctness
        d = sw.update(seq[t], theta)
        c, s = naive.update(seq[t], theta)
        assert np.array_equal(d.counts, c) and np.array_equal(d.switch, s)
    sw.reset(n_envs)
    t0 = time.perf_counter()
    for t in range(n_steps):
        sw.update(seq[t], theta)
    ring = (time.perf_counter() - t0) / n_steps
    naive.reset(n_envs, n_steps, n_comp)
    t0 = time.perf_counter()
    for t in range(n_steps):
        naive.update(seq[t], theta)
    rescan = (time.perf_counter() - t0) / n_steps
    return ring, rescan


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--window", type=int, default=10)
    args = ap.parse_args()
    print(
        f"PeakWindowSwitcher.update, A = 7, window = {args.window}, n_peaks = 8, "
        f"{args.steps} steps (best of 3)"
    )
    print(f"{'n_envs':>7}  {'ring ms/step':>13}  {'rescan ms/step':>15}  {'rescan/ring':>11}")
    for n_envs in (1, 100, 1000):
        runs = [bench(n_envs, args.steps, args.window) for _ in range(3)]
        ring = min(r[0] for r in runs)
        rescan = min(r[1] for r in runs)
        print(f"{n_envs:>7}  {ring * 1e3:>13.4f}  {rescan * 1e3:>15.4f}  {rescan / ring:>11.2f}")
    print("target: <= 0.2 ms per step for 100 envs")


if __name__ == "__main__":
    main()
