"""Where an ensemble's insertion episodes end: the vial's offset from the slot during the descent.

Rolls the ensemble alone (no shield) out on MuJoCo insertion and prints, per episode, its
outcome, the vial's horizontal distance from the slot axis (xy, mm) and its height above the
goal point (dz, mm; the vial rests on the rack's top at dz = 30.5 and is seated at 0) at the
end, and its xy the first time it came below each of several heights.

The last columns say where the release began (the vial's dz and xy at the first step the
fingers' observed opening grew by more than 2 mm over the grasp's width) and how far the hand
slid down along the vial (mm) from the lift to the end. The grasp column says where the
fingers began to close: the step, the TCP's height above the vial's centre then (mm), and
the narrowest opening observed (mm; the fingers close on a 20 mL vial at about 27.7 mm, so
an opening far below it closed on nothing or on the cap).

    python scripts/insertion_probe.py CHECKPOINT [--episodes 16] [--seed-base 500000]
        [--gripper-vote M] [--sim pybullet]
"""

from __future__ import annotations

import argparse

import numpy as np

from safechem_core.layout import GOAL_POS, GRIPPER, OBJECT_POS, TCP_POS

HEIGHTS_MM = (80, 50, 40, 35, 32)
NEAR_MM = 30.0  # horizontal distance that counts as over the rack (mm)
LIFTED_M = 0.02  # the vial this far above where it started is held: the grasp's width is known
OPENING_MM = 2.0  # growth of the observed finger opening over the grasp's that marks a release


def probe(
    checkpoint: str,
    episodes: int,
    seed_base: int,
    vote: float | None = None,
    sim: str = "mujoco",
) -> list[str]:
    """One line per episode (see the module docstring)."""
    import torch

    from safechem_core.ensemble.estimator import BcRnnEnsemble
    from safechem_core.pipeline.runner import EnsemblePolicy, run_in

    torch.set_num_threads(1)
    est = BcRnnEnsemble.load(checkpoint, device="cpu", hidden_reset="never", gripper_vote_m=vote)
    seeds = [seed_base + i for i in range(episodes)]
    results = run_in(sim, "insertion", EnsemblePolicy(est), seeds, record=True)
    lines = []
    for r in results:
        assert r.obs is not None  # recorded: record=True
        obj, goal = r.obs[:, OBJECT_POS], r.obs[:, GOAL_POS]
        xy = np.linalg.norm(obj[:, :2] - goal[:, :2], axis=1) * 1000
        dz = (obj[:, 2] - goal[:, 2]) * 1000
        kind = "success" if r.success else (r.violation_kind or "timeout")
        line = f"{kind:8s} len {r.length:3d} end xy {xy[-1]:5.1f} mm dz {dz[-1]:6.1f} mm"
        for h in HEIGHTS_MM:
            idx = np.flatnonzero((dz < h) & (xy < NEAR_MM))
            line += f" | dz<{h}: xy {xy[idx[0]]:5.1f}@{idx[0]}" if len(idx) else f" | dz<{h}: -"
        low = dz < 45
        line += f" | min xy while dz<45: {xy[low].min() if low.any() else float('nan'):5.1f}"
        lifted = np.flatnonzero(obj[:, 2] > obj[0, 2] + LIFTED_M)
        i = int(lifted[0]) if len(lifted) else None
        width_mm = r.obs[:, GRIPPER].sum(axis=1) * 1000
        hand_above_vial = r.obs[:, TCP_POS][:, 2] - obj[:, 2]
        line += _release(width_mm, xy, dz, i) + _slip(hand_above_vial, i)
        line += _grasp(width_mm, hand_above_vial)
        lines.append(line)
    return lines


def _release(width_mm: np.ndarray, xy: np.ndarray, dz: np.ndarray, lifted: int | None) -> str:
    """Where the release began (module docstring), from the observed finger opening (mm);
    `lifted`: the first step the vial was held aloft (None: never)."""
    if lifted is None:
        return " | release: -"
    grasp = width_mm[lifted]
    after = np.flatnonzero((np.arange(len(dz)) > lifted) & (width_mm > grasp + OPENING_MM))
    if not len(after):
        return " | release: -"
    i = after[0]
    return f" | release at dz {dz[i]:5.1f} xy {xy[i]:4.1f}@{i}"


def _slip(hand_above_vial_m: np.ndarray, lifted: int | None) -> str:
    """How far the hand slid down along the vial between the lift and the end (mm): a vial
    that jams on the rack's top while the hand goes on down slips in the grasp."""
    if lifted is None:
        return " | slip: -"
    return f" | slip {(hand_above_vial_m[lifted] - hand_above_vial_m[-1]) * 1000:5.1f}"


def _grasp(width_mm: np.ndarray, hand_above_vial_m: np.ndarray) -> str:
    """Where the fingers began to close (module docstring)."""
    closing = np.flatnonzero(width_mm < width_mm[0] - 10.0)
    if not len(closing):
        return " | grasp: -"
    i = int(closing[0])
    return (
        f" | grasp@{i} hand {hand_above_vial_m[i] * 1000:5.1f} mm above the vial,"
        f" narrowest {width_mm.min():4.1f} mm"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint")
    ap.add_argument("--episodes", type=int, default=16)
    ap.add_argument("--seed-base", type=int, default=500000, help="the validation seeds")
    ap.add_argument(
        "--gripper-vote", type=float, default=None, help="read the gripper as the members' vote"
    )
    ap.add_argument("--sim", default="mujoco", help="the simulator (mujoco or pybullet)")
    args = ap.parse_args()
    lines = probe(args.checkpoint, args.episodes, args.seed_base, args.gripper_vote, args.sim)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
