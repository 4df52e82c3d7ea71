"""Does the arm track alike in both engines? A policy rollout's actions replayed open loop.

Rolls the ensemble alone out in `--sim` (closed loop), then replays its first `--steps`
actions open loop from the same episode seed in MuJoCo and in PyBullet, and prints the TCP's
height (mm) and the largest joint difference from the closed-loop rollout (mrad) at a few
steps. Equal replays mean the engines track the same targets alike, so a closed-loop
difference between them comes from the targets the policy chose there.

    python scripts/replay_open_loop.py CHECKPOINT [--sim pybullet] [--task insertion]
        [--seeds 20000,20002] [--steps 100]
"""

from __future__ import annotations

import argparse

import numpy as np

from safechem_core.layout import JOINT_POS

AT_STEPS = (40, 60, 80, 95)


def _replay(sim: str, task: str, seed: int, actions: np.ndarray) -> np.ndarray:
    """The observations `(T, 29)` after each of `actions` `(T, 8)`, open loop from `seed`."""
    from safechem_core import make_env

    env = make_env(sim, task, n_envs=1)
    try:
        env.reset(seed=np.array([seed]))
        return np.array([env.step(a[None])[0][0] for a in actions])
    finally:
        env.close()


def replay(checkpoint: str, sim: str, task: str, seeds: list[int], steps: int) -> list[str]:
    """One line per seed and step of `AT_STEPS` (see the module docstring)."""
    import torch

    from safechem_core.ensemble.estimator import BcRnnEnsemble
    from safechem_core.pipeline.runner import EnsemblePolicy, run_in

    torch.set_num_threads(1)
    est = BcRnnEnsemble.load(checkpoint, device="cpu", hidden_reset="never")
    results = run_in(sim, task, EnsemblePolicy(est), seeds, n_envs=1, record=True)
    lines = []
    for r, seed in zip(results, seeds):
        assert r.obs is not None and r.actions is not None  # recorded: record=True
        closed = r.obs[1 : steps + 1]
        open_loop = {s: _replay(s, task, seed, r.actions[:steps]) for s in ("mujoco", "pybullet")}
        for k in (k for k in AT_STEPS if k <= len(closed)):
            line = f"policy in {sim} seed {seed} step {k}: TCP z {closed[k - 1, 2] * 1000:6.1f}"
            for s, o in open_loop.items():
                off = np.abs(o[k - 1, JOINT_POS] - closed[k - 1, JOINT_POS]).max() * 1000
                line += f" | replay {s} {o[k - 1, 2] * 1000:6.1f} (joints {off:4.1f} mrad off)"
            lines.append(line)
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint")
    ap.add_argument("--sim", default="pybullet", help="where the policy runs closed loop")
    ap.add_argument("--task", default="insertion")
    ap.add_argument("--seeds", default="20000,20002", help="episode seeds, comma-separated")
    ap.add_argument("--steps", type=int, default=100, help="actions replayed")
    a = ap.parse_args()
    seeds = [int(s) for s in a.seeds.split(",")]
    print("\n".join(replay(a.checkpoint, a.sim, a.task, seeds, a.steps)))


if __name__ == "__main__":
    main()
