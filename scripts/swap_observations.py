"""Which observation block moves a policy in PyBullet? Feed it MuJoCo's, one block at a time.

Runs PyBullet and MuJoCo side by side on the same episode seeds with the same actions: the
ensemble alone acts on PyBullet's observation, with the named blocks (`layout.OBS_BLOCKS`)
replaced by MuJoCo's. Prints the TCP's height (mm) in PyBullet after `--steps` steps, per
seed, for no swap and for each block, then all of them (the policy then acts on MuJoCo's
observation alone: MuJoCo's closed loop, which PyBullet follows open loop within a
millimetre). A block whose swap brings the heights to MuJoCo's is one the policy reads
differently in the two engines.

    python scripts/swap_observations.py CHECKPOINT [--task insertion]
        [--seeds 20000,20002,20004,20006] [--steps 60]
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from safechem_core.layout import OBS_BLOCKS, OBS_SLICES


def tcp_height_mm(
    est: Any, task: str, seeds: np.ndarray, steps: int, swap: list[str]
) -> np.ndarray:
    """PyBullet's TCP heights `(len(seeds),)` (mm) after `steps`, MuJoCo's `swap` blocks fed to
    the ensemble `est` (reset here: every call starts its episodes afresh)."""
    from safechem_core import make_env

    est.reset(n_envs=len(seeds))
    pb, mj = (make_env(s, task, n_envs=len(seeds)) for s in ("pybullet", "mujoco"))
    try:
        obs_pb, obs_mj = pb.reset(seed=seeds)[0], mj.reset(seed=seeds)[0]
        for _ in range(steps):
            feed = obs_pb.copy()
            for block in swap:
                feed[:, OBS_SLICES[block]] = obs_mj[:, OBS_SLICES[block]]
            action = np.asarray(est.predict(feed).action)
            obs_pb, obs_mj = pb.step(action)[0], mj.step(action)[0]
    finally:
        pb.close()
        mj.close()
    return np.asarray(obs_pb[:, 2]) * 1000


def main() -> None:
    import torch

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint")
    ap.add_argument("--task", default="insertion")
    ap.add_argument("--seeds", default="20000,20002,20004,20006")
    ap.add_argument("--steps", type=int, default=60)
    a = ap.parse_args()
    from safechem_core.ensemble.estimator import BcRnnEnsemble

    torch.set_num_threads(1)
    est = BcRnnEnsemble.load(a.checkpoint, device="cpu", hidden_reset="never")
    seeds = np.array([int(s) for s in a.seeds.split(",")])
    names = [name for name, _ in OBS_BLOCKS]
    for swap in [[], *([n] for n in names), names]:
        z = tcp_height_mm(est, a.task, seeds, a.steps, swap)
        label = "+".join(swap) if swap else "none (PyBullet's own)"
        print(f"MuJoCo's {label:>40s} fed: TCP z {np.round(z, 1)} mm after {a.steps} steps")


if __name__ == "__main__":
    main()
