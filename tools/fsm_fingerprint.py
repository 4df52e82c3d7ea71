"""Fingerprints of the FSM and the simulators' robot models, to check a refactor is bit-identical.

    python tools/fsm_fingerprint.py                    # print the hashes as JSON
    python tools/fsm_fingerprint.py --out ref.json     # ... and write them
    python tools/fsm_fingerprint.py --check ref.json   # exit 1 if any hash differs

What is hashed (sha256 of the raw float64 / int bytes, so one ulp anywhere changes it):

* ``scene/<task>``: the MuJoCo scene of each task (``build_scene``, so ``add_fp3`` too), as
  the spec's XML and as every array of the compiled ``mjModel``;
* ``pybullet/fp3``: the robot ``load_fp3`` builds (joint and dynamics info of every link,
  the finger gear) and its joint, finger and wrist-sensor states over 50 steps towards an
  offset target;
* ``demos/<task>``: 8 ``fsm-demo`` demonstrations per task collected in MuJoCo with
  ``collect_episodes`` (seed 0): their obs, actions, states and phases;
* ``takeover/<task>/<seed>``: the ``fsm`` backup taking over mid-episode (8 envs, seeds 7
  and 8, handover after 10-250 steps) from states the demonstrator reached with a smooth
  random joint offset and random gripper flips (the perturbation of
  ``safechem_fsm.trials.run_takeover``): every step's obs and action, and the backup's
  phases and unrecoverable reasons;
* ``runner/<task>/record=<bool>``: ``pipeline.runner.run_episodes`` over 7 seeds in 4 MuJoCo
  envs (so slots refill), with the simulator raising once mid-run (the fault path), driven
  by the demonstrator alone and wrapped to report a sigma2, member actions, a switch and a
  fault: every field of every `EpisodeResult`, the progress calls and the step count.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

TASKS = ("lift", "pick_place", "insertion")
#: the phases and unrecoverable reasons the takeovers went through (printed to stderr)
VISITED: set[str] = set()


def _sha(*parts: Any) -> str:
    h = hashlib.sha256()
    for part in parts:
        if isinstance(part, np.ndarray):
            h.update(str(part.dtype).encode() + str(part.shape).encode())
            h.update(np.ascontiguousarray(part).tobytes())
        else:
            h.update(json.dumps(part, sort_keys=True, default=str).encode())
    return h.hexdigest()


def scene_hashes(task: str) -> dict[str, str]:
    """The spec XML and the compiled model's arrays of `task`'s MuJoCo scene."""
    from safechem_mujoco.scene import build_scene

    from safechem_core.tasks import load_task

    spec, handles = build_scene(load_task(task))
    model = spec.compile()
    arrays = []
    for name in sorted(dir(model)):
        if name.startswith("_"):
            continue
        value = getattr(model, name)
        if isinstance(value, np.ndarray):
            arrays.append((name, value))
    return {
        "xml": _sha(spec.to_xml()),
        "model": _sha(*[a for pair in arrays for a in pair]),
        "handles": _sha(repr(handles)),
    }


def pybullet_hash() -> str:
    """`load_fp3`'s robot: its static info and 50 steps of motion."""
    import pybullet as p
    from safechem_pybullet.robot import connect_direct, load_fp3

    client = connect_direct()
    try:
        p.setPhysicsEngineParameter(fixedTimeStep=0.004, physicsClientId=client)
        robot = load_fp3(client)
        body = robot.body_id
        info: list[Any] = []
        for j in range(p.getNumJoints(body, physicsClientId=client)):
            info.append(p.getJointInfo(body, j, physicsClientId=client))
        for j in range(-1, p.getNumJoints(body, physicsClientId=client)):
            info.append(p.getDynamicsInfo(body, j, physicsClientId=client))
        for c in range(p.getNumConstraints(physicsClientId=client)):
            uid = p.getConstraintUniqueId(c, physicsClientId=client)
            info.append(p.getConstraintInfo(uid, physicsClientId=client))
        info.append(repr(robot.joint_indices) + repr(robot.finger_indices))
        info.append([robot.tcp_link_index, robot.flange_link_index, robot.wrist_joint_index])
        info.append(sorted(robot.link_indices.items()))
        info.append([robot._links, robot._lift])
        target = np.asarray(robot.description.home) + 0.1
        states = []
        for _ in range(50):
            robot.set_joint_targets(target, 0.04)
            robot.step()
            states.append(
                np.concatenate(
                    [robot.joint_positions(), robot.finger_positions(), robot.wrist_wrench()]
                )
            )
        return _sha(repr(info), np.stack(states))
    finally:
        p.disconnect(physicsClientId=client)


def demo_hash(task: str) -> str:
    """8 fsm-demo demonstrations of `task` in MuJoCo (seed 0, 8 envs, 1 worker)."""
    from safechem_core.demos import collect_episodes

    eps, counts = collect_episodes("mujoco", task, 8, seed=0, n_envs=8, workers=1)
    parts: list[Any] = [counts]
    for ep in eps:
        parts += [ep.episode, ep.success, ep.violation, ep.obs, ep.actions, ep.states, ep.phases]
    return _sha(*parts)


def takeover_hash(task: str, n_envs: int = 8, seed: int = 7) -> str:
    """The fsm backup taking over from perturbed demonstrator states (handover at 10-250)."""
    from safechem_core import create, make_env

    env = make_env("mujoco", task, n_envs=n_envs)
    perturber = create("backup", "fsm-demo")
    backup = create("backup", "fsm", task=task)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    perturber.reset(n_envs=n_envs)
    backup.reset(n_envs=n_envs)
    handover = rng.integers(10, 251, size=n_envs)
    flip = np.zeros(n_envs, dtype=bool)
    offset = np.zeros((n_envs, 7))
    a_ou = float(np.exp(-env.control_dt_s / 0.3))
    lo, hi = np.asarray(env.action_low), np.asarray(env.action_high)
    running = np.ones(n_envs, dtype=bool)
    taken = np.zeros(n_envs, dtype=bool)
    parts: list[Any] = [handover]
    for t in range(800):
        state = env.task_state()
        newly = running & ~taken & (handover <= t)
        if newly.any():
            backup.reset(mask=newly)
            taken |= newly
        action = perturber.act(state, obs, running & ~taken).action.copy()
        offset = a_ou * offset + np.sqrt(1 - a_ou**2) * 0.05 * rng.standard_normal((n_envs, 7))
        flip ^= rng.random(n_envs) < 0.01
        action[:, :7] += offset
        action[flip, 7] = np.where(action[flip, 7] > 0.04, 0.0, 0.08)
        if taken.any():
            out = backup.act(state, obs, running & taken)
            action[taken] = out.action[taken]
            parts += [out.phase, out.unrecoverable]
            VISITED.update(f"{task}:{p}" for p, r in zip(out.phase, taken) if r)
            VISITED.update(f"{task}:{u.split(' (')[0]}" for u in out.unrecoverable if u)
        parts += [np.asarray(obs, dtype=np.float64), np.asarray(action, dtype=np.float64)]
        obs, _, term, trunc, info = env.step(np.clip(action, lo, hi))
        fin = running & (info["success"] | info["safety_violation"] | term | trunc)
        running &= ~fin
        if not running.any():
            break
    parts.append(t)
    env.close()
    return _sha(*parts)


class _FakeEnsemble:
    """A `Policy` around the demonstrator that also reports a sigma2, member actions, a switch
    and a fault, so that `run_episodes` records every field."""

    estimator_s = 0.0

    def __init__(self, backup: Any) -> None:
        self.backup = backup

    def reset(self, n_envs: Any = None, mask: Any = None, seeds: Any = None) -> None:
        self.backup.reset(n_envs=n_envs, mask=mask)
        self.estimator_s += 0.001

    def step(self, obs: np.ndarray, state: Any) -> Any:
        from safechem_core.pipeline.runner import StepOut

        out = self.backup.act(state, obs, np.ones(state.n_envs, dtype=bool))
        a = np.asarray(out.action)
        n = state.n_envs
        switched = a[:, 7] < 0.04
        return StepOut(
            a,
            sigma2=a[:, :7] ** 2,
            member_actions=np.stack([a, a + 1.0]),
            switched=switched,
            switch_step=np.where(switched, 3, -1),
            fault=["closed" if f else None for f in switched[:n]],
        )


class _FlakyEnv:
    """A `TaskEnv` wrapper whose `step` raises once, at call `fail_at`."""

    def __init__(self, env: Any, fail_at: int) -> None:
        self.env, self.fail_at, self.calls = env, fail_at, 0
        self.n_envs, self.seeds_per_env = env.n_envs, env.seeds_per_env

    def reset(self, **kw: Any) -> Any:
        return self.env.reset(**kw)

    def task_state(self) -> Any:
        return self.env.task_state()

    def step(self, action: np.ndarray) -> Any:
        self.calls += 1
        if self.calls == self.fail_at:
            raise RuntimeError("flaky")
        return self.env.step(action)


def runner_hash(task: str, record: bool) -> str:
    """`run_episodes` on MuJoCo: 4 envs, 7 seeds (slots refill), one simulator fault."""
    from safechem_core import create, make_env
    from safechem_core.pipeline.runner import BackupPolicy, Timings, run_episodes

    seeds = [11, 12, 13, 14, 15, 16, 17]
    parts: list[Any] = []
    for policy_kind in ("backup", "fake"):
        env = make_env("mujoco", task, n_envs=4, max_episode_steps=400)
        flaky = _FlakyEnv(env, fail_at=300)
        backup = create("backup", "fsm-demo")
        policy: Any = BackupPolicy(backup) if policy_kind == "backup" else _FakeEnsemble(backup)
        done: list[int] = []
        tm = Timings()
        results = run_episodes(
            flaky,  # type: ignore[arg-type]
            policy,
            seeds,
            record=record,
            trace_seeds=(12, 16),
            progress=done.append,
            timings=tm,
        )
        parts += [done, tm.steps, policy.estimator_s > 0, flaky.calls]
        for r in results:
            parts += [r.seed, r.success, r.violation_kind, r.length, r.switched, r.switch_step]
            parts.append(r.fault)
            for arr in (r.obs, r.actions, r.sigma2, r.member_actions, r.rewards, r.states):
                parts.append(None if arr is None else np.asarray(arr))
        env.close()
    return _sha(*parts)


def fingerprint(sections: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    if "scene" in sections:
        for task in TASKS:
            out[f"scene/{task}"] = scene_hashes(task)
    if "pybullet" in sections:
        out["pybullet/fp3"] = pybullet_hash()
    if "takeover" in sections:
        for task in TASKS:
            for seed in (7, 8):
                out[f"takeover/{task}/{seed}"] = takeover_hash(task, seed=seed)
        print("takeovers went through: " + ", ".join(sorted(VISITED)), file=sys.stderr)
    if "runner" in sections:
        for task in ("lift", "insertion"):
            for record in (True, False):
                out[f"runner/{task}/record={record}"] = runner_hash(task, record)
    if "demos" in sections:
        for task in TASKS:
            out[f"demos/{task}"] = demo_hash(task)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, help="write the hashes to this JSON file")
    parser.add_argument("--check", type=Path, help="compare with the hashes in this JSON file")
    parser.add_argument(
        "--sections",
        default="scene,pybullet,takeover,runner,demos",
        help="comma-separated subset of scene, pybullet, takeover, runner, demos",
    )
    args = parser.parse_args(argv)
    got = fingerprint(args.sections.split(","))
    print(json.dumps(got, indent=2, sort_keys=True))
    if args.out:
        args.out.write_text(json.dumps(got, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    if args.check:
        ref = json.loads(args.check.read_text(encoding="utf-8"))
        bad = [k for k in got if ref.get(k) != got[k]]
        for k in bad:
            print(f"DIFFERS: {k}", file=sys.stderr)
        if bad:
            return 1
        print(f"all {len(got)} fingerprints match {args.check}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
