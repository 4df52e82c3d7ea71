"""Is the ensemble better than copying the velocity? Teacher-forced errors on held-out demos.

With joint-position targets tracked by stiff PD servos, a demo's label is mostly the servo's
lag: ``target - q ~ g * qdot`` with ``g ~ kv/kp = 0.1 s`` (fp3.toml) explains 97.7-99.3 % of
its variance per joint on fsm-demo lift demos. So a trained ensemble must be measured
against that one-line predictor, not by its NLL: a policy that loses to it has learned
nothing the observation did not already say. `teacher_forced_error` feeds each held-out demo's
recorded observations to the estimator step by step (its LSTM state carried as at run time)
and compares its mean action with the recorded target, beside the two baselines.

`grasp_posture_spread` measures how much a demo set's grasp posture varies where the object
position does not explain it (the demonstrator's hidden per-episode style).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..datasets.robomimic import Episode
from ..layout import GRIPPER_OPEN_M, JOINT_POS, JOINT_VEL, OBJECT_POS
from ..robot import load_description
from .data import previous_commands, velocity_gain
from .estimator import BcRnnEnsemble


@dataclass(frozen=True)
class TeacherForcedError:
    """Mean absolute error per arm joint (rad) over every step of the held-out demos.

    Attributes:
        ensemble: `(7,)` of the ensemble's mean action.
        members: `(7,)` of the members' actions, averaged over the members.
        copy_velocity: `(7,)` of ``q + g * qdot`` with g fitted on the training demos.
        copy_velocity_kv_kp: `(7,)` of ``q + (kv/kp) * qdot`` with the servo gains.
        gain: `(7,)` the fitted g (s).
        n_demos, n_steps: what was measured.
    """

    ensemble: np.ndarray
    members: np.ndarray
    copy_velocity: np.ndarray
    copy_velocity_kv_kp: np.ndarray
    gain: np.ndarray
    n_demos: int
    n_steps: int

    @property
    def ratio(self) -> np.ndarray:
        """`(7,)` ensemble error / copy-the-velocity error (below 1: the ensemble is better)."""
        out: np.ndarray = self.ensemble / np.maximum(self.copy_velocity, 1e-12)
        return out

    def as_dict(self) -> dict[str, object]:
        """JSON-able numbers (rad), rounded to 0.1 mrad."""

        def r(x: np.ndarray) -> list[float]:
            return [round(float(v), 5) for v in x]

        return {
            "ensemble": r(self.ensemble), "members": r(self.members),
            "copy_velocity": r(self.copy_velocity),
            "copy_velocity_kv_kp": r(self.copy_velocity_kv_kp), "ratio": r(self.ratio),
            "gain_s": r(self.gain), "n_demos": self.n_demos, "n_steps": self.n_steps,
        }  # fmt: skip


def teacher_forced_actions(
    estimator: BcRnnEnsemble, episodes: Sequence[Episode]
) -> list[np.ndarray]:
    """Per demo, the members' actions `(M, T, 8)` on its recorded observations.

    All demos run as one batch of envs from a fresh state; a demo that has ended repeats its
    last observation (those steps are dropped). A ``command_delta`` ensemble is told the
    command the demonstrator executed at each step (`BcRnnEnsemble.observe_command`).
    """
    n = len(episodes)
    lengths = [ep.length for ep in episodes]
    estimator.reset(n_envs=n)
    commands = [previous_commands(ep) for ep in episodes]
    steps: list[np.ndarray] = []
    for t in range(max(lengths)):
        obs = np.stack([ep.obs[min(t, ep.length - 1)] for ep in episodes])
        if t > 0:  # what the demonstrator executed, not what the ensemble would have
            estimator.observe_command(np.stack([c[min(t, len(c) - 1)] for c in commands]))
        steps.append(estimator.predict(obs).member_actions)
    stacked = np.stack(steps, axis=2)  # (M, N, T, 8)
    return [stacked[:, i, : lengths[i]] for i in range(n)]


def teacher_forced_error(
    estimator: BcRnnEnsemble,
    held_out: Sequence[Episode],
    train: Sequence[Episode],
) -> TeacherForcedError:
    """The estimator's teacher-forced joint errors on `held_out` beside the baselines (the
    velocity gain is fitted on `train`, the demos the ensemble learned from)."""
    gain = velocity_gain(train)
    d = load_description()
    kv_kp = np.asarray(d.kv) / np.asarray(d.kp)
    acts = teacher_forced_actions(estimator, held_out)
    err_mean, err_members, err_copy, err_kvkp = [], [], [], []
    for ep, a in zip(held_out, acts):
        label = ep.actions[:, :7]
        q, qd = ep.obs[:, JOINT_POS], ep.obs[:, JOINT_VEL]
        err_mean.append(np.abs(a.mean(axis=0)[:, :7] - label))
        err_members.append(np.abs(a[:, :, :7] - label[None]).mean(axis=0))
        err_copy.append(np.abs(q + gain * qd - label))
        err_kvkp.append(np.abs(q + kv_kp * qd - label))

    def mean(parts: list[np.ndarray]) -> np.ndarray:
        out: np.ndarray = np.concatenate(parts).mean(axis=0)
        return out

    return TeacherForcedError(
        ensemble=mean(err_mean),
        members=mean(err_members),
        copy_velocity=mean(err_copy),
        copy_velocity_kv_kp=mean(err_kvkp),
        gain=gain,
        n_demos=len(held_out),
        n_steps=int(sum(ep.length for ep in held_out)),
    )


def velocity_gain_learned(
    estimator: BcRnnEnsemble, episodes: Sequence[Episode], delta: float = 0.05
) -> np.ndarray:
    """`(7,)` per joint, how much the ensemble's target moves per unit of joint velocity
    (s): the mean of ``(a_j(qdot + delta e_j) - a_j(qdot)) / delta`` over every step of
    `episodes`, with joint j's velocity input offset by `delta` (rad/s) throughout.

    The closed loop's velocity feedback: the servo's torque is ``kp (target - q) - kv qdot``,
    so a policy whose target rises by more than kv/kp per unit of velocity (0.1 s on the
    FP3) drives the joint with negative damping; the demos' least-squares gain is 0.116-0.122 s.
    """
    copies: list[Episode] = list(episodes)
    for j in range(7):
        for ep in episodes:
            obs = ep.obs.copy()
            obs[:, JOINT_VEL.start + j] += delta
            copies.append(Episode(name=f"{ep.name}+v{j}", obs=obs, actions=ep.actions))
    acts = teacher_forced_actions(estimator, copies)
    n = len(episodes)
    base = np.concatenate([a.mean(axis=0) for a in acts[:n]])
    out = np.zeros(7)
    for j in range(7):
        moved = np.concatenate([a.mean(axis=0) for a in acts[(j + 1) * n : (j + 2) * n]])
        out[j] = float(np.mean(moved[:, j] - base[:, j]) / delta)
    return out


def grasp_posture_spread(
    episodes: Sequence[Episode],
    radius_m: float = 0.02,
    min_neighbours: int = 6,
    closing_m: float = 0.07,
) -> np.ndarray:
    """`(7,)` per joint, the spread (std, rad) of the grasp posture at one object position.

    The grasp posture is the joint position at each demo's first step whose gripper command
    is below `closing_m` (the hand starts to close). For every demo with at least
    `min_neighbours` demos (itself included) whose object stood within `radius_m` (xy) of its
    own at that step, the std over those neighbours; the mean over such demos. What is left
    is what the object position does not decide: the demonstrator's per-episode style.
    """
    postures, positions = [], []
    for ep in episodes:
        closing = np.flatnonzero(ep.actions[:, 7] < min(closing_m, GRIPPER_OPEN_M))
        if closing.size:
            postures.append(ep.obs[closing[0], JOINT_POS])
            positions.append(ep.obs[closing[0], OBJECT_POS][:2])
    y, xy = np.asarray(postures), np.asarray(positions)
    if len(y) < min_neighbours:
        raise ValueError(f"only {len(y)} demos close the hand: too few for a spread")
    dist = np.linalg.norm(xy[:, None] - xy[None], axis=-1)
    spreads = [
        y[row <= radius_m].std(axis=0) for row in dist if (row <= radius_m).sum() >= min_neighbours
    ]
    if not spreads:
        raise ValueError(f"no demo has {min_neighbours} neighbours within {radius_m} m")
    out: np.ndarray = np.mean(spreads, axis=0)
    return out
