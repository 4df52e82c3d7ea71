"""Does an ensemble succeed on its own (MuJoCo lift by default)? Train a variant, roll it out.

Plain script (no asserts): trains the quick preset with overrides on a demos file (or loads a
checkpoint), prints its teacher-forced joint errors on the file's held-out (mask/valid) demos
against the copy-the-velocity baseline (`safechem_core.ensemble.diagnostics`), runs seeded lift
rollouts of the ensemble alone (no Shield) and prints success, violations and the completion
time (mean steps of the successful episodes) with 95 % Wilson intervals, violation kinds, how
many episodes got the vial lifted (object centre above 0.18 m) and how close it came to the
goal, and the mean / peak joint variance on succeeding vs failing episodes. ``--json`` appends
one line per evaluation to a file.

    python bench/bench_quick_recipe.py --demos runs/x/demos/lift.hdf5 --out /tmp/q.pt \
        --set action_frame=joint_delta --set subset_fraction=0.5 --hidden-reset never
    python bench/bench_quick_recipe.py --checkpoint /tmp/q.pt --episodes 48 --seed-base 20000
    python bench/bench_quick_recipe.py --posture runs/x/demos/lift.hdf5   # style spread only

Collect the demos with
``safechem-shield collect-demos --sims mujoco --tasks lift --demos 450 --n-envs 16``.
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


def train(demos: str, out: str, overrides: dict[str, Any], preset: str = "quick") -> None:
    """Train `preset` with `overrides` on `demos` into `out`; print the final NLLs."""
    from safechem_core.ensemble.config import train_config
    from safechem_core.ensemble.train import train_ensemble

    cfg = train_config(preset, **overrides)
    res = train_ensemble(demos, cfg, out)
    nll = [(round(r["train_nll"], 2), r.get("valid_nll") and round(r["valid_nll"], 2))
           for r in res.final()]  # fmt: skip
    print(f"trained in {res.seconds:.0f} s; final (train, valid) NLL per member: {nll}")


def teacher_forced(ckpt: str, demos: str, hidden_reset: str) -> dict[str, Any]:
    """Print the teacher-forced per-joint errors on the held-out demos; return them."""
    import torch

    from safechem_core.datasets.robomimic import read_robomimic
    from safechem_core.ensemble.diagnostics import teacher_forced_error, velocity_gain_learned
    from safechem_core.ensemble.estimator import BcRnnEnsemble

    torch.set_num_threads(1)
    ds = read_robomimic(demos, with_hash=False)
    reset: Any = int(hidden_reset) if hidden_reset.isdigit() else hidden_reset
    est = BcRnnEnsemble.load(ckpt, device="cpu", hidden_reset=reset)
    err = teacher_forced_error(est, ds.split("valid"), ds.split("train"))
    d = err.as_dict()
    d["velocity_gain_learned_s"] = velocity_gain_learned(est, ds.split("valid")[:12]).tolist()
    print(f"teacher-forced |error| per joint (mrad) on {err.n_demos} held-out demos "
          f"({err.n_steps} steps): ensemble {np.round(err.ensemble * 1e3, 2).tolist()}, "
          f"copy-velocity {np.round(err.copy_velocity * 1e3, 2).tolist()}, ratio "
          f"{np.round(err.ratio, 2).tolist()}; learned velocity gain (s) "
          f"{np.round(d['velocity_gain_learned_s'], 3).tolist()} (fitted on the demos "
          f"{np.round(err.gain, 3).tolist()}, kv/kp 0.1)")  # fmt: skip
    return d


def posture(demos: str) -> None:
    """Print the grasp-posture spread the object position does not explain."""
    from safechem_core.datasets.robomimic import read_robomimic
    from safechem_core.ensemble.diagnostics import grasp_posture_spread

    ds = read_robomimic(demos, with_hash=False)
    spread = grasp_posture_spread(ds.episodes)
    speed = [float(np.linalg.norm(ep.obs[-1, 16:23])) for ep in ds.episodes]
    print(f"{demos}: {len(ds.episodes)} demos, mean length "
          f"{np.mean([ep.length for ep in ds.episodes]):.1f} steps; grasp-posture spread at a "
          f"fixed object position (rad, per joint): {np.round(spread, 3).tolist()}; joint "
          f"speed at the last step {np.mean(speed):.3f} rad/s (mean)")  # fmt: skip


def _wilson(k: int, n: int) -> str:
    from safechem_core.metrics.intervals import wilson_interval

    ci = wilson_interval(k, n)
    return f"{100 * k / max(n, 1):.1f} % [{100 * ci[0]:.1f}, {100 * ci[1]:.1f}]" if ci else "-"


def evaluate(
    ckpt: str,
    episodes: int,
    seed_base: int,
    hidden_reset: str,
    mode: str,
    members: str = "all",
    where: tuple[str, str] = ("mujoco", "lift"),
    gripper_vote_m: float | None = None,
    max_steps: int | None = None,
) -> dict[str, Any]:
    """Roll the ensemble alone (its first `members`, or all) out on `where` (simulator, task;
    MuJoCo lift by default), `max_steps` a episode (None: the task's); print the outcome
    summary; return it."""
    import torch

    from safechem_core import make_env
    from safechem_core.ensemble.estimator import BcRnnEnsemble
    from safechem_core.pipeline.runner import EnsemblePolicy, run_episodes

    torch.set_num_threads(1)
    reset: Any = int(hidden_reset) if hidden_reset.isdigit() else hidden_reset
    k = None if members == "all" else int(members)
    est = BcRnnEnsemble.load(ckpt, device="cpu", hidden_reset=reset, action_mode=mode,  # type: ignore[arg-type]
                             members=k, gripper_vote_m=gripper_vote_m)  # fmt: skip
    limit = {} if max_steps is None else {"max_episode_steps": max_steps}
    env = make_env(where[0], where[1], n_envs=16, **limit)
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
    n_viol = sum(r.violation_kind is not None for r in res)
    steps = np.array([r.length for r in res if r.success], dtype=float)
    mean_steps = steps.mean() if steps.size else float("nan")
    half = 1.96 * steps.std(ddof=1) / np.sqrt(steps.size) if steps.size > 1 else 0.0
    print(
        f"success {_wilson(int(ok.sum()), len(res))}, violations "
        f"{_wilson(n_viol, len(res))}, completion {mean_steps:.1f} +- {half:.1f} steps"
    )
    print(
        f"members={members} hidden_reset={hidden_reset} action_mode={mode}: "
        f"success {ok.sum()}/{len(res)} {kinds}; "
        f"lifted {lifted.sum()}; reached goal <=2 cm {(gmin <= 0.02).sum()}, <=4 cm "
        f"{(gmin <= 0.04).sum()}; mean var succ/fail {fmt(mean_var[ok])}/{fmt(mean_var[~ok])}, "
        f"peak var {fmt(peak_var[ok])}/{fmt(peak_var[~ok])}; {wall:.0f} s"
    )
    return {
        "n": len(res), "success": int(ok.sum()), "violations": n_viol, "kinds": kinds,
        "completion_steps": float(steps.mean()) if steps.size else None,
        "completion_steps_sd": float(steps.std(ddof=1)) if steps.size > 1 else None,
        "lifted": int(lifted.sum()), "within_4cm": int((gmin <= 0.04).sum()),
        "seed_base": seed_base, "hidden_reset": hidden_reset, "action_mode": mode,
        "members": members, "simulator": where[0], "task": where[1],
        "gripper_vote_m": gripper_vote_m, "max_steps": max_steps,
    }  # fmt: skip


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--demos", help="robomimic demos to train on")
    p.add_argument("--out", default="/tmp/bench_quick_recipe.pt", help="checkpoint to write")
    p.add_argument("--checkpoint", help="evaluate this checkpoint instead of training")
    p.add_argument("--preset", default="quick", help="training preset (quick, cpu, paper)")
    p.add_argument("--set", action="append", default=[], help="preset override k=v")
    p.add_argument("--episodes", type=int, default=16)
    p.add_argument("--seed-base", type=int, default=10_000)
    p.add_argument("--hidden-reset", default="never,seq_length", help="comma-separated")
    p.add_argument("--action-mode", default="best_mode")
    p.add_argument("--sim", default="mujoco", help="simulator of the rollouts")
    p.add_argument("--task", default="lift", help="task of the rollouts")
    p.add_argument("--members", default="all", help="comma-separated sizes, e.g. 1,3,5,all")
    p.add_argument("--gripper-vote", type=float, help="read the gripper as the members' vote "
                   "at this width (m; BcRnnEnsembleSettings.gripper_vote_m)")  # fmt: skip
    p.add_argument("--max-steps", type=int, help="episode length limit (default: the task's)")
    p.add_argument("--posture", help="only print this demos file's grasp-posture spread")
    p.add_argument("--label", default="", help="a name for this row in --json")
    p.add_argument("--json", help="append one JSON line per evaluation to this file")
    a = p.parse_args()
    if a.posture:
        posture(a.posture)
        return
    ckpt = a.checkpoint
    overrides = {k: _value(v) for k, v in (kv.split("=", 1) for kv in a.set)}
    if ckpt is None:
        if not a.demos:
            p.error("--demos or --checkpoint is required")
        train(a.demos, a.out, overrides, a.preset)
        ckpt = a.out
    for reset in a.hidden_reset.split(","):
        tf = teacher_forced(ckpt, a.demos, reset) if a.demos else None
        for members in a.members.split(","):
            trained_here = a.checkpoint is None  # a loaded checkpoint's recipe is its own
            row: dict[str, Any] = {"label": a.label, "checkpoint": ckpt, "demos": a.demos,
                                   "overrides": overrides,
                                   "preset": a.preset if trained_here else None}  # fmt: skip
            if tf is not None:
                row["teacher_forced"] = tf
            where = (a.sim, a.task)
            row.update(
                evaluate(
                    ckpt,
                    a.episodes,
                    a.seed_base,
                    reset,
                    a.action_mode,
                    members,
                    where,
                    a.gripper_vote,
                    a.max_steps,
                )
            )
            if a.json:
                with open(a.json, "a") as fh:
                    fh.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
