"""Soak: 10^6 Shield steps on the FP3's joint space with random injected faults.

    python bench/soak_shield.py [--steps 1000000] [--n-envs 1] [--fault-rate 0.002]

Faults drawn per step (seeded), each from a clean episode again and again (episodes reset every
`--episode` steps): the estimator raises, hangs past its budget, returns NaN, the wrong shape,
complex or object arrays, or a command outside the envelope (100 rad, a 0.5 rad jump, a 5 m
gripper); the backup raises, hangs, returns NaN, a short phase list or a command outside the
envelope; the joint sensors read NaN, inf, out of range or jump. Every commanded action is
checked against the envelope here, independently of the Shield: finite, inside the position
limits and the gripper range, within one period's velocity bound of the previous command.
Prints the counts, p50 / p99 / p99.9 / max step latency, and the resident memory at the start,
after 10 % and at the end. Exit status 1 if any command left the envelope.
"""

from __future__ import annotations

import argparse
import gc
import logging
import os
import resource
import sys
import threading
import time

import numpy as np

from safechem_core.interfaces import (
    BackupController,
    BackupOutput,
    EstimatorOutput,
    SwitchDecision,
    Switcher,
    TaskState,
    UncertaintyEstimator,
)
from safechem_core.layout import CONTROL_DT_S, GRIPPER, JOINT_POS, JOINT_VEL, OBS_DIM
from safechem_core.robot import load_description
from safechem_core.schemas import Thresholds
from safechem_core.shield import Shield

FP3 = load_description()
HOME = np.asarray(FP3.home)
LOWER, UPPER = np.asarray(FP3.command_lower), np.asarray(FP3.command_upper)
STEP = np.asarray(FP3.joint_vel_limit) * CONTROL_DT_S

EST_FAULTS = ("raise", "hang", "nan", "shape", "complex", "object", "far", "jump", "gripper")
BACKUP_FAULTS = ("b_raise", "b_hang", "b_nan", "b_short_phase", "b_far")
SENSOR_FAULTS = ("s_nan", "s_inf", "s_range", "s_jump")
FAULTS = EST_FAULTS + BACKUP_FAULTS + SENSOR_FAULTS
HANG_S = 0.12  # longer than the estimator's default budget (5 periods, 100 ms)
BACKUP_HANG_S = 1.05  # longer than the backup's default budget (50 periods, 1 s)


class Injector:
    """Decides, per step, which fault (if any) to inject; seeded."""

    def __init__(self, rate: float, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        self.rate = rate
        self.current: str | None = None
        self.counts = dict.fromkeys(FAULTS, 0)

    def draw(self) -> None:
        self.current = None
        if self.rng.random() < self.rate:
            self.current = FAULTS[int(self.rng.integers(len(FAULTS)))]
            self.counts[self.current] += 1


def smooth_toward(q: np.ndarray, goal: np.ndarray) -> np.ndarray:
    a = np.empty((q.shape[0], 8))
    a[:, :7] = q + np.clip(0.1 * (goal - q), -0.5 * STEP, 0.5 * STEP)
    a[:, 7] = 0.04
    return a


class Arm:
    """A kinematic FP3: joints move toward their targets at most at the velocity limits."""

    def __init__(self, n: int, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        self.n = n
        self.reset()

    def reset(self) -> None:
        self.q = HOME + self.rng.uniform(-0.2, 0.2, (self.n, 7))
        self.qd = np.zeros((self.n, 7))
        self.width = np.full(self.n, 0.08)
        self.goal = np.clip(HOME + self.rng.uniform(-0.8, 0.8, (self.n, 7)), LOWER, UPPER)

    def step(self, action: np.ndarray) -> None:
        dq = np.clip(action[:, :7] - self.q, -STEP, STEP)
        self.qd = dq / CONTROL_DT_S
        self.q = self.q + dq
        self.width = np.clip(action[:, 7], 0.0, 0.08)

    def state(self) -> TaskState:
        n, z3 = self.n, np.zeros((self.n, 3))
        quat = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        return TaskState(
            joint_pos=self.q.copy(),
            joint_vel=self.qd.copy(),
            finger_pos=np.repeat(self.width[:, None] / 2, 2, axis=1),
            tcp_pos=z3,
            tcp_quat=quat,
            object_pos=z3,
            object_quat=quat,
            object_linvel=z3,
            object_angvel=z3,
            goal_pos=z3,
            grasped=np.zeros(n, bool),
            finger_contacts=np.zeros((n, 2), bool),
            wrist_force=z3,
            wrist_torque=z3,
            step=np.zeros(n, np.int64),
        )


def observe(state: TaskState) -> np.ndarray:
    obs = np.zeros((state.n_envs, OBS_DIM))
    obs[:, 3] = 1.0
    obs[:, GRIPPER] = state.finger_pos
    obs[:, JOINT_POS] = state.joint_pos
    obs[:, JOINT_VEL] = state.joint_vel
    return obs


class SoakEstimator(UncertaintyEstimator):
    n_members = 2

    def __init__(self, inj: Injector, arm: Arm) -> None:
        self.inj, self.arm = inj, arm

    def reset(self, n_envs: int | None = None, mask: np.ndarray | None = None) -> None:
        pass

    def predict(self, obs: np.ndarray) -> EstimatorOutput:
        f = self.inj.current
        a = smooth_toward(obs[:, JOINT_POS], self.arm.goal)
        n = a.shape[0]
        sigma2 = np.full((n, 8), 1e-8)
        if f == "raise":
            raise RuntimeError("injected")
        if f == "hang":
            time.sleep(HANG_S)
        if f == "nan":
            a[0, 3] = np.nan
        if f == "shape":
            a = a[:, :5]
        if f == "complex":
            a = a + 1j
        if f == "object":
            a = a.astype(object)
        if f == "far":
            a[0, 0] = 100.0
        if f == "jump":
            a[0, 1] += 0.5
        if f == "gripper":
            a[0, 7] = 5.0
        return EstimatorOutput(a, sigma2, np.zeros((2, n, 8)))


class SoakBackup(BackupController):
    robot = "fp3"

    def __init__(self, inj: Injector) -> None:
        self.inj = inj

    def reset(self, n_envs: int | None = None, mask: np.ndarray | None = None) -> None:
        pass

    def act(
        self, state: TaskState, obs: np.ndarray, mask: np.ndarray | None = None
    ) -> BackupOutput:
        f = self.inj.current
        n = state.n_envs
        a = smooth_toward(np.nan_to_num(state.joint_pos, posinf=0.0, neginf=0.0), HOME)
        phase: list[str] = ["home"] * n
        if f == "b_raise":
            raise RuntimeError("injected")
        if f == "b_hang":
            time.sleep(BACKUP_HANG_S)
        if f == "b_nan":
            a[0, 2] = np.nan
        if f == "b_short_phase":
            phase = phase[:-1]
        if f == "b_far":
            a[:, :7] = 100.0
        return BackupOutput(a, phase, [None] * n)


class NeverSwitch(Switcher):
    def reset(self, n_envs: int | None = None, mask: np.ndarray | None = None) -> None:
        pass

    def update(self, sigma2: np.ndarray, theta: np.ndarray) -> SwitchDecision:
        n, a = sigma2.shape
        return SwitchDecision(np.zeros((n, a), bool), np.zeros((n, a), np.int64), np.zeros(n, bool))


def corrupt(state: TaskState, fault: str | None) -> TaskState:
    if fault == "s_nan":
        state.joint_pos[0, 4] = np.nan
    elif fault == "s_inf":
        state.joint_pos[0, 3] = np.inf
    elif fault == "s_range":
        state.joint_pos[0, 5] = 10.0
    elif fault == "s_jump":
        state.joint_pos[0, 0] += 0.5
    return state


def rss_mib() -> float:
    try:
        with open(f"/proc/{os.getpid()}/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except OSError:  # not Linux: peak RSS is the best we have
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def outside(action: np.ndarray, prev: np.ndarray | None, valid: np.ndarray) -> int:
    """How many rows of `action` leave the envelope (checked here, not by the Shield)."""
    bad = ~np.all(np.isfinite(action), axis=1)
    with np.errstate(invalid="ignore"):
        bad |= np.any(action[:, :7] < LOWER - 1e-12, axis=1)
        bad |= np.any(action[:, :7] > UPPER + 1e-12, axis=1)
        bad |= (action[:, 7] < 0.0) | (action[:, 7] > 0.08)
        if prev is not None:
            rows = valid & np.all(np.isfinite(prev), axis=1)
            bad[rows] |= np.any(np.abs(action[rows, :7] - prev[rows, :7]) > STEP + 1e-9, axis=1)
    return int(bad.sum())


def main() -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    ap.add_argument("--steps", type=int, default=1_000_000)
    ap.add_argument("--n-envs", type=int, default=1)
    ap.add_argument("--fault-rate", type=float, default=0.002)
    ap.add_argument("--episode", type=int, default=200, help="steps between resets")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    logging.getLogger("safechem.shield").setLevel(logging.CRITICAL)  # faults are expected here
    inj = Injector(args.fault_rate, args.seed)
    arm = Arm(args.n_envs, args.seed)
    thr = Thresholds(
        quantiles=[0.95],
        components=list(range(7)),
        theta=[[1e-4] * 7],
        bandwidths=[1e-5] * 7,
        n_samples=[100] * 7,
    )
    # default budgets: 5 control periods for the estimator, 50 for the backup
    shield = Shield(SoakEstimator(inj, arm), NeverSwitch(), SoakBackup(inj), thr)
    # written now, every page: np.zeros maps zero pages lazily, so filling it step by step
    # grew the RSS by 8 bytes a step (the +6.9 MiB over 900,000 steps the first soak showed)
    lat = np.full(args.steps, np.nan, dtype=np.float64)
    sources = {"learned": 0, "backup": 0, "hold": 0}
    notes = {"learned rejected": 0, "backup clamped": 0, "hold": 0, "invalid (home)": 0}
    outside_count = 0
    shield.reset(args.n_envs)
    prev: np.ndarray | None = None
    gc.collect()
    rss0 = rss_mib()
    threads0 = threading.active_count()
    rss_mid = rss0
    t_start = time.perf_counter()
    for t in range(args.steps):
        if t and t % args.episode == 0:
            arm.reset()
            shield.reset(mask=np.ones(args.n_envs, dtype=bool))
            prev = None
        inj.draw()
        state = corrupt(arm.state(), inj.current)
        obs = observe(state)
        t0 = time.perf_counter()
        action, info = shield.step(obs, state)
        lat[t] = time.perf_counter() - t0
        outside_count += outside(action, prev, info.command_valid)
        for s in info.source:
            sources[s] += 1
        for e in info.envelope:
            for kind in ("learned rejected", "backup clamped", "hold"):
                notes[kind] += int(e is not None and f"{kind}: " in e)
        notes["invalid (home)"] += int((~info.command_valid).sum())
        prev = np.where(info.command_valid[:, None], action, np.nan)
        arm.step(action)
        if t == args.steps // 10:
            rss_mid = rss_mib()  # after warm-up: allocator pools, caches
    wall = time.perf_counter() - t_start
    gc.collect()
    rss1 = rss_mib()
    p50, p99, p999 = np.percentile(lat, [50, 99, 99.9]) * 1e3
    print(
        f"shield soak: {args.steps:,} steps, n_envs={args.n_envs}, fault rate {args.fault_rate}"
        f" per step, wall {wall:.1f} s ({args.steps / wall:,.0f} steps/s incl. the arm double)"
    )
    print(f"  injected: {inj.counts}")
    print(f"  controller steps: {sources}")
    print(f"  envelope actions: {notes}")
    print(f"  commands outside the envelope (checked independently): {outside_count}")
    print(
        f"  step latency: p50 {p50:.3f} ms  p99 {p99:.3f} ms  p99.9 {p999:.3f} ms  "
        f"max {lat.max() * 1e3:.3f} ms"
    )
    print(
        f"  memory (RSS): start {rss0:.1f} MiB, after 10% {rss_mid:.1f} MiB, end {rss1:.1f} MiB;"
        f" threads {threads0} -> {threading.active_count()}"
    )
    print(f"  crashed: no (every fault handled; load average {os.getloadavg()[0]:.2f})")
    shield.close()
    return 1 if outside_count else 0


if __name__ == "__main__":
    sys.exit(main())
