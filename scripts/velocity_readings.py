"""Do the engines report the same joint velocities for the same motion? No policy involved.

Runs the scripted demonstrator (``fsm-demo``) in MuJoCo, replays its first `--steps` actions
open loop in MuJoCo and in PyBullet from the same episode seed, and prints per joint: the
RMS velocity MuJoCo reads, the RMS difference of the two engines' readings, the RMS
difference of their control-step finite differences ``(q_t - q_{t-1}) / 0.02 s`` (the motion
itself), and PyBullet's reading over MuJoCo's (sum of magnitudes). Close motions with
readings further apart mean the engines shape the velocity differently within a control step
(PyBullet's servo sets it at once on a new target, MuJoCo's moves it against the inertia).

    python scripts/velocity_readings.py [--task insertion] [--seeds 20000,20002] [--steps 150]
"""

from __future__ import annotations

import argparse

import numpy as np
from replay_open_loop import _replay

from safechem_core.layout import CONTROL_DT_S, JOINT_POS, JOINT_VEL


def _rms(x: np.ndarray) -> str:
    return " ".join(f"{v:5.3f}" for v in np.sqrt((x**2).mean(axis=0)))


def readings(task: str, seeds: list[int], steps: int) -> list[str]:
    """A block of lines per seed (see the module docstring)."""
    from safechem_core import create
    from safechem_core.pipeline.runner import BackupPolicy, run_in

    lines = []
    for seed in seeds:
        demo = BackupPolicy(create("backup", "fsm-demo"))
        r = run_in("mujoco", task, demo, [seed], record=True)[0]
        assert r.actions is not None  # recorded: record=True
        mj, pb = (_replay(s, task, seed, r.actions[:steps]) for s in ("mujoco", "pybullet"))
        fd_mj, fd_pb = (np.diff(o[:, JOINT_POS], axis=0) / CONTROL_DT_S for o in (mj, pb))
        ratio = np.abs(pb[:, JOINT_VEL]).sum(0) / np.abs(mj[:, JOINT_VEL]).sum(0)
        lines += [
            f"seed {seed}, {len(mj)} steps of {task}, joints 1-7 (rad/s):",
            f"  MuJoCo's reading, RMS             {_rms(mj[:, JOINT_VEL])}",
            f"  readings, RMS difference          {_rms(mj[:, JOINT_VEL] - pb[:, JOINT_VEL])}",
            f"  finite differences, RMS diff.     {_rms(fd_mj - fd_pb)}",
            "  PyBullet's reading / MuJoCo's     " + " ".join(f"{v:5.3f}" for v in ratio),
        ]
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="insertion")
    ap.add_argument("--seeds", default="20000,20002", help="episode seeds, comma-separated")
    ap.add_argument("--steps", type=int, default=150, help="actions replayed")
    a = ap.parse_args()
    seeds = [int(s) for s in a.seeds.split(",")]
    print("\n".join(readings(a.task, seeds, a.steps)))


if __name__ == "__main__":
    main()
