"""Does a quick-preset ensemble succeed at MuJoCo lift on its own? Train a variant, roll it out.

Plain script (no asserts): trains the quick preset with overrides on a demos file (or loads a
checkpoint), runs seeded lift rollouts of the ensemble alone (no Shield) and prints success,
violation kinds, how many episodes got the vial lifted (object centre above 0.18 m) and how
close it came to the goal, and the mean / peak joint variance on succeeding vs failing episodes.

    python bench/bench_quick_recipe.py --demos runs/x/demos/lift.hdf5 --out /tmp/q.pt \
        --set action_frame=joint_delta --set subset_fraction=0.5 --hidden-reset never
    python bench/bench_quick_recipe.py --checkpoint /tmp/q.pt --episodes 48 --seed-base 20000

Collect the demos with ``safechem-shield demos --sim mujoco --task lift -n 450 --n-envs 16``.
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import numpy as np


def _value(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def train(demos: str, out: str, overrides: dict[str, Any]) -> None:
    """Train the quick preset with `overrides` on `demos` into `out`; print the final NLLs."""
    from safechem_core.ensemble.config import train_config
    from safechem_core.ensemble.train import train_ensemble

    cfg = train_config("quick", **overrides)
    res = train_ensemble(demos, cfg, out)
    nll = [(round(r["train_nll"], 2), r.get("valid_nll") and round(r["valid_nll"], 2))
           for r in res.final()]  # fmt: skip
    print(f"trained in {res.seconds:.0f} s; final (train, valid) NLL per member: {nll}")


def evaluate(ckpt: str, episodes: int, seed_base: int, hidden_reset: str, mode: str) -> None:
    """Roll the ensemble alone out on MuJoCo lift; print the outcome summary."""
    import torch

    from safechem_core import make_env
    from safechem_core.ensemble.estimator import BcRnnEnsemble
    from safechem_core.pipeline.runner import EnsemblePolicy, run_episodes

    torch.set_num_threads(1)
    reset: Any = int(hidden_reset) if hidden_reset.isdigit() else hidden_reset
    est = BcRnnEnsemble.load(ckpt, device="cpu", hidden_reset=reset, action_mode=mode)  # type: ignore[arg-type]
    env = make_env("mujoco", "lift", n_envs=16)
    t0 = time.perf_counter()
    try:
        res = run_episodes(env, EnsemblePolicy(est), [seed_base + i for i in range(episodes)],
                           record=True)  # fmt: skip
    finally:
        env.close()
    kinds: dict[str, int] = {}
    for r in res:
        k = "success" if r.success else (r.violation_kind or "timeout")
        kinds[k] = kinds.get(k, 0) + 1
    ok = np.array([r.success for r in res])
    lifted = np.array([r.obs[:, 25].max() > 0.18 for r in res])  # obs[:, 23:26] object_pos
    gmin = np.array([np.linalg.norm(r.obs[:, 23:26] - r.obs[:, 26:29], axis=1).min() for r in res])
    mean_var = np.array([r.sigma2[:, :7].mean() for r in res])
    peak_var = np.array([r.sigma2[:, :7].max() for r in res])

    def fmt(x: np.ndarray) -> str:
        return f"{x.mean():.2e}" if x.size else "-"

    wall = time.perf_counter() - t0
    print(
        f"hidden_reset={hidden_reset} action_mode={mode}: success {ok.sum()}/{len(res)} {kinds}; "
        f"lifted {lifted.sum()}; reached goal <=2 cm {(gmin <= 0.02).sum()}, <=4 cm "
        f"{(gmin <= 0.04).sum()}; mean var succ/fail {fmt(mean_var[ok])}/{fmt(mean_var[~ok])}, "
        f"peak var {fmt(peak_var[ok])}/{fmt(peak_var[~ok])}; {wall:.0f} s"
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--demos", help="robomimic demos to train on")
    p.add_argument("--out", default="/tmp/bench_quick_recipe.pt", help="checkpoint to write")
    p.add_argument("--checkpoint", help="evaluate this checkpoint instead of training")
    p.add_argument("--set", action="append", default=[], help="quick-preset override k=v")
    p.add_argument("--episodes", type=int, default=16)
    p.add_argument("--seed-base", type=int, default=10_000)
    p.add_argument("--hidden-reset", default="never,seq_length", help="comma-separated")
    p.add_argument("--action-mode", default="best_mode")
    a = p.parse_args()
    ckpt = a.checkpoint
    if ckpt is None:
        if not a.demos:
            p.error("--demos or --checkpoint is required")
        overrides = dict(kv.split("=", 1) for kv in a.set)
        train(a.demos, a.out, {k: _value(v) for k, v in overrides.items()})
        ckpt = a.out
    for reset in a.hidden_reset.split(","):
        evaluate(ckpt, a.episodes, a.seed_base, reset, a.action_mode)


if __name__ == "__main__":
    main()
