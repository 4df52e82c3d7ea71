"""When does the ensemble's variance tell failing episodes from successful ones?

An episode-level AUROC can rank failures well for a reason no shield can use in time: a
timeout runs on after the successes have ended. This script asks the causal question on a
pipeline run directory's held-out ensemble-alone episodes: at step t, among the episodes
still running, how well does the running mean (steps 0..t, monitored joints) of
``log(sigma2 / reference)`` rank the ones that will fail? The reference is
``signal-per-step``'s: the successful calibration rollouts' median sigma2 at each step
(`safechem_core.pipeline.detection.step_reference`), so no test episode enters it.

    python scripts/separation_over_time.py RUN [--sim pybullet] [--task insertion] [--size 5]
        [--steps 25,50,100,150,200,250]
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

import numpy as np

from safechem_core.metrics import auroc, bootstrap_ci
from safechem_core.pipeline.detection import step_reference
from safechem_core.pipeline.rollouts import load_rollouts
from safechem_core.pipeline.traces import TRACES_SUFFIX, load_traces
from safechem_core.schemas import Thresholds


def running_log_ratio(sigma2: np.ndarray, reference: np.ndarray, comps: list[int]) -> np.ndarray:
    """`(min(T, H),)`: the running mean over steps of the joints' mean log(sigma2 / reference)."""
    m = min(sigma2.shape[0], reference.shape[0])
    lr = np.log(np.maximum(sigma2[:m, comps], np.finfo(np.float64).tiny) / reference[:m]).mean(1)
    return np.cumsum(lr) / np.arange(1, m + 1)


def _auroc_of(y: np.ndarray, score: np.ndarray) -> Callable[[np.ndarray], float | None]:
    """The AUROC of a resample of (y, score) by its indices, for `bootstrap_ci`."""
    return lambda i: auroc(y[i], score[i])


def separation(run: Path, sim: str, task: str, size: int, steps: list[int]) -> list[str]:
    """One line per step in `steps` (see the module docstring)."""
    cells = sorted((run / "evaluation" / "cells").glob(f"{sim}__{task}__ensemble__m{size}__none__g*"
                                                       f"{TRACES_SUFFIX}"))  # fmt: skip
    if not cells:
        raise SystemExit(f"no ensemble-alone traces for {sim}/{task}/m{size} under {run}")
    traces = load_traces(cells)
    cal = load_rollouts(run / "rollouts" / sim / task / f"m{size}.hdf5")
    comps = list(Thresholds.load(run / "calibration" / sim / task / f"m{size}" /
                                 "thresholds.json").components)  # fmt: skip
    ref = step_reference(cal.sigma2, cal.success, comps)
    if ref is None:
        raise SystemExit("too few successful calibration rollouts for a per-step reference")
    runs = [running_log_ratio(np.asarray(s), ref, comps) for s in traces.sigma2]
    lines = [f"{sim}/{task} M={size}: {traces.n_episodes} test episodes, "
             f"{int((~traces.success).sum())} failed; reference horizon {ref.shape[0]} steps "
             f"from {int(cal.success.sum())} successful calibration rollouts"]  # fmt: skip
    for t in steps:
        live = [e for e, r in enumerate(runs) if r.shape[0] > t]  # running at t, inside H
        y = ~traces.success[live]
        score = np.array([runs[e][t] for e in live])
        a = auroc(y, score) if live else None
        ci = None if a is None else bootstrap_ci(_auroc_of(y, score), len(live))
        shown = "--" if a is None else f"{a:.3f}" + (f" [{ci[0]:.2f}, {ci[1]:.2f}]" if ci else "")
        lines.append(f"  step {t:4d}: {len(live):3d} running, {int(y.sum()):3d} will fail, "
                     f"AUROC {shown}")  # fmt: skip
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="a pipeline run directory (`safechem-shield demo`)")
    ap.add_argument("--sim", default="pybullet")
    ap.add_argument("--task", default="insertion")
    ap.add_argument("--size", type=int, default=5)
    ap.add_argument("--steps", default="25,50,100,150,200,250")
    args = ap.parse_args()
    steps = [int(s) for s in args.steps.split(",")]
    print("\n".join(separation(args.run, args.sim, args.task, args.size, steps)))


if __name__ == "__main__":
    main()
