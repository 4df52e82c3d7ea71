"""Where a demonstration set's held object is beside its goal during the final descent.

For each demo of a robomimic file written by `safechem-shield collect-demos`, the object's
horizontal distance from the goal at the first step it is within 8 cm and within 4 cm of the
height where the demo ends (near the goal), and the largest gap between the executed joint
targets and the recorded labels over those steps (the DART perturbation the labels correct).
A policy that reaches the slot 7-10 mm off its axis needs demos that were there too.

    python scripts/demo_alignment.py DEMOS.hdf5 [MORE.hdf5 ...] [--demos 300]
"""

from __future__ import annotations

import argparse

import numpy as np

from safechem_core.demos import state_slice

NEAR_GOAL_M = 0.05  # horizontal distance that counts as "at the goal" (m)


def alignment(path: str, n_demos: int) -> dict[str, np.ndarray]:
    """Per demo: offsets (m) 8 and 4 cm above the final height, and the perturbation (rad)."""
    import h5py

    executed = state_slice("executed_action")
    out: dict[str, list[float]] = {"8cm": [], "4cm": [], "perturbation": []}
    with h5py.File(path, "r") as f:
        names = sorted(f["data"].keys(), key=lambda s: int(s.split("_")[-1]))[:n_demos]
        for name in names:
            d = f["data"][name]
            obj, goal = d["obs/object_pos"][:], d["obs/goal_pos"][:]
            xy = np.linalg.norm(obj[:, :2] - goal[:, :2], axis=1)
            height = obj[:, 2] - obj[-1, 2]
            for key, dz in (("8cm", 0.08), ("4cm", 0.04)):
                idx = np.flatnonzero((height < dz) & (xy < NEAR_GOAL_M))
                if len(idx):
                    out[key].append(float(xy[idx[0]]))
            near = np.flatnonzero((height < 0.08) & (xy < NEAR_GOAL_M))
            if len(near):
                gap = d["states"][:, executed][near, :7] - d["actions"][near, :7]
                out["perturbation"].append(float(np.abs(gap).max()))
    return {k: np.asarray(v) for k, v in out.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="+", help="robomimic demo files")
    ap.add_argument("--demos", type=int, default=300, help="demos read per file")
    args = ap.parse_args()
    for path in args.files:
        a = alignment(path, args.demos)
        mm = {k: a[k] * 1000 for k in ("8cm", "4cm")}
        print(f"{path} ({len(a['8cm'])} demos)")
        for k, v in mm.items():
            print(f"  offset from the goal {k} above the end: median {np.median(v):.2f} mm, "
                  f"p90 {np.percentile(v, 90):.2f}, max {v.max():.2f}")  # fmt: skip
        p = a["perturbation"] * 1000
        print(f"  largest |executed - label| there: median {np.median(p):.1f} mrad, "
              f"p90 {np.percentile(p, 90):.1f}")  # fmt: skip


if __name__ == "__main__":
    main()
