"""How MuJoCo's physics step changes what the joint servos do and what the velocity sensors say.

Plain script (no asserts). For each physics step it prints, side by side:

* joint 7's velocity readings after a 16 mrad target step (the servo asks kp · e = 33 N·m of a
  12 N·m motor: it saturates), against the servo's first-order lag kv / kp;
* over a 600-step random-walk target sequence that saturates the wrist servos now and then,
  every joint's velocity-reading error against a 0.25 ms reference (mean, and the fraction of
  control steps more than 0.05 rad/s off), and the joint-position error;
* the physics cost, ms per control step for one env, and its ratio to the default step's.

At 2 ms the saturated wrist servos chatter (the clamped force flips between ±12 N·m every
physics step), which these numbers show; `safechem_mujoco.config.DEFAULT_TIMESTEP_S` says why
the default is 1 ms.

    python bench/bench_servo_step.py                       # 2, 1 and 0.5 ms against 0.25 ms
    python bench/bench_servo_step.py --steps 0.002 0.001 --pybullet
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from safechem_core import make_env
from safechem_core.layout import CONTROL_DT_S, JOINT_POS, JOINT_VEL
from safechem_core.robot import load_description


def _targets(home: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    """A random walk of joint targets (5 mrad a step, pulled back to home), gripper open."""
    rng = np.random.default_rng(seed)
    q, out = home.copy(), []
    for _ in range(n):
        q = q + rng.normal(0.0, 0.005, 7) - 0.02 * (q - home)
        out.append(np.r_[q, 0.08])
    return np.array(out)


def _replay(sim: str, timestep: float | None, actions: np.ndarray) -> tuple[np.ndarray, float]:
    """Observations (n + 1, 29) of an open-loop replay, and ms of wall time per control step."""
    kw = {} if timestep is None else {"timestep_s": timestep}
    env = make_env(sim, "lift", n_envs=1, seed=0, **kw)
    try:
        obs, _ = env.reset(seed=np.array([0]))
        rows = [obs[0]]
        t0 = time.perf_counter()
        for a in actions:
            rows.append(env.step(a[None])[0][0])
        ms = (time.perf_counter() - t0) / len(actions) * 1e3
    finally:
        env.close()
    return np.array(rows), ms


def _step_response(sim: str, timestep: float | None, home: np.ndarray) -> np.ndarray:
    """Joint 7's velocity readings over 5 control steps after a 16 mrad step from home."""
    target = home.copy()
    target[6] += 0.0163
    obs, _ = _replay(sim, timestep, np.tile(np.r_[target, 0.08], (5, 1)))
    return obs[1:, JOINT_VEL][:, 6]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--steps", type=float, nargs="+", default=[0.002, 0.001, 0.0005])
    ap.add_argument("--pybullet", action="store_true", help="add PyBullet at its default step")
    ap.add_argument("--n", type=int, default=600, help="control steps of the target walk")
    args = ap.parse_args()
    desc = load_description()
    rate = desc.kp[6] / desc.kv[6]
    lag = 0.0163 * rate * np.exp(-rate * CONTROL_DT_S * np.arange(1, 6))
    home = np.asarray(desc.home, dtype=float)
    actions = _targets(home, args.n)
    ref, _ = _replay("mujoco", 0.00025, actions)
    runs = [("mujoco", s) for s in args.steps] + ([("pybullet", None)] if args.pybullet else [])
    np.set_printoptions(precision=3, suppress=True)
    print(f"joint 7 after a 16 mrad step, first-order lag: {lag}")
    base_ms = None
    for sim, step in runs:
        obs, ms = _replay(sim, step, actions)
        base_ms = ms if base_ms is None else base_ms
        err = np.abs(obs[:, JOINT_VEL] - ref[:, JOINT_VEL])
        q_err = np.abs(obs[:, JOINT_POS] - ref[:, JOINT_POS]).max() * 1e3
        label = f"{sim} {'default' if step is None else f'{step * 1e3:g} ms'}"
        print(f"\n{label}: {ms:.2f} ms a control step ({ms / base_ms:.2f}x the first row)")
        print(f"  joint 7 step response: {_step_response(sim, step, home)}")
        print(f"  velocity error vs 0.25 ms, mean per joint (rad/s): {err.mean(axis=0)}")
        print(f"  control steps > 0.05 rad/s off, per joint:         {(err > 0.05).mean(axis=0)}")
        print(f"  worst joint-position error: {q_err:.2f} mrad")


if __name__ == "__main__":
    main()
