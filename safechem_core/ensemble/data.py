"""Training data for the ensemble: normalisation, sequence windows, member subsets, batches.

numpy only. A window is `seq_length` consecutive steps of one demo starting at any step; a
window that runs past the demo's end repeats its last step and masks those steps out of the
loss (robomimic pads such windows the same way, without the mask).
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..datasets.robomimic import Episode
from ..demos import STATE_COLUMNS
from ..errors import DatasetError
from ..layout import JOINT_POS, JOINT_VEL, N_JOINTS, OBS_DIM
from .features import features, needs_previous_joints, previous_joints


def _executed_columns() -> slice:
    start = 0
    for key, width in STATE_COLUMNS:
        if key == "executed_action":
            return slice(start, start + N_JOINTS)
        start += width
    raise AssertionError("STATE_COLUMNS has no executed_action block")


_EXECUTED = _executed_columns()


def previous_commands(ep: Episode) -> np.ndarray:
    """`(T, 7)` the joint command the servos held when each step was observed: the command
    executed at the step before (``states``' executed_action column, where the demonstrator
    added noise to it; the recorded action otherwise), and at step 0 the joint positions
    (an env starts holding its initial posture)."""
    executed = (
        ep.states[:, _EXECUTED]
        if ep.states is not None and ep.states.ndim == 2 and ep.states.shape[1] >= _EXECUTED.stop
        else ep.actions[:, :N_JOINTS]
    )
    out = np.empty((ep.length, N_JOINTS))
    out[0] = ep.obs[0, JOINT_POS]
    out[1:] = executed[:-1]
    return out


def velocity_gain(episodes: Sequence[Episode]) -> np.ndarray:
    """`(7,)` per joint, the least-squares gain g of ``target - joint_pos ~ g * joint_vel``
    over the demos (s): the one-line "copy the velocity" predictor of a joint_delta label.

    For a PD servo tracking a moving target the lag is ``(target - q) ~ (kv/kp) * qdot`` plus
    an acceleration term; the FP3 servos have kv/kp = 0.1 s (fp3.toml) and the fitted gain
    comes out 0.116-0.121 s on fsm-demo lift demos (the joints' own damping adds to kv).
    """
    _check_layout(episodes, "joint_delta_vel")
    delta = np.concatenate([ep.actions[:, :7] - ep.obs[:, JOINT_POS] for ep in episodes])
    vel = np.concatenate([ep.obs[:, JOINT_VEL] for ep in episodes])
    den = np.maximum(np.sum(vel * vel, axis=0), 1e-12)
    gain: np.ndarray = np.sum(delta * vel, axis=0) / den
    return gain


def joint_reference(obs: np.ndarray, frame: str, vel_gain: np.ndarray | None) -> np.ndarray:
    """`(..., 7)` what a frame's label is relative to: 0 (absolute), the joint positions
    (joint_delta), or the joint positions plus `vel_gain` times the velocities
    (joint_delta_vel); `obs` `(..., 29)`."""
    x = np.asarray(obs, dtype=np.float64)
    if frame == "absolute":
        return np.zeros((*x.shape[:-1], 7))
    if frame == "command_delta":
        raise ValueError(
            "action_frame='command_delta' is relative to the previous command, which the "
            "observation does not hold (data.previous_commands, the estimator's own state)"
        )
    ref = x[..., JOINT_POS]
    if frame == "joint_delta_vel":
        if vel_gain is None:
            raise ValueError("action_frame='joint_delta_vel' needs its velocity gain")
        ref = ref + np.asarray(vel_gain) * x[..., JOINT_VEL]
    return ref


def with_features(episodes: Sequence[Episode], name: str) -> list[Episode]:
    """The demos with their observations replaced by the `name` features."""
    if name == "raw":
        return list(episodes)
    prev = needs_previous_joints(name)
    return [
        dataclasses.replace(
            ep, obs=features(name, ep.obs, previous_joints(ep.obs) if prev else None)
        )
        for ep in episodes
    ]


def learning_view(
    episodes: Sequence[Episode],
    frame: str,
    feature_set: str,
    vel_gain: np.ndarray | None,
    chunk_length: int = 1,
) -> list[Episode]:
    """What the members learn from: the demos' actions in `frame` (`in_action_frame`, in
    chunks of `chunk_length`) and their observations as `feature_set` features, for
    ``command_delta`` with `command_features` appended (both read the demos' 29-D
    observations and absolute actions, so they are computed from the demos as recorded)."""
    labels = in_action_frame(episodes, frame, vel_gain, chunk_length)
    seen = with_features(episodes, feature_set)
    if frame == "command_delta":
        seen = [
            dataclasses.replace(f, obs=command_features(f.obs, ep.obs, previous_commands(ep)))
            for f, ep in zip(seen, episodes)
        ]
    return [dataclasses.replace(f, actions=lab.actions) for f, lab in zip(seen, labels)]


def command_features(feats: np.ndarray, obs: np.ndarray, commands: np.ndarray) -> np.ndarray:
    """`feats` with the servo's position error ``commands - obs[..., JOINT_POS]`` (7 columns,
    rad) appended: what a ``command_delta`` member reads besides its feature transform."""
    return np.concatenate([feats, commands - obs[..., JOINT_POS]], axis=-1)


def _check_layout(episodes: Sequence[Episode], frame: str) -> None:
    for ep in episodes:
        if ep.obs.ndim != 2 or ep.obs.shape[1] != OBS_DIM:
            raise DatasetError(
                f"{ep.name}: obs has shape {ep.obs.shape} but action_frame={frame!r} needs the "
                f"{OBS_DIM}-D layout observations (joint positions at {JOINT_POS}). Fix: read "
                "the dataset with the default obs_keys or use action_frame='absolute'."
            )


def frame_reference(ep: Episode, frame: str, vel_gain: np.ndarray | None) -> np.ndarray:
    """`(T, 7)` what a demo's joint labels are relative to in `frame` (`joint_reference`;
    ``command_delta``: `previous_commands`)."""
    if frame == "command_delta":
        return previous_commands(ep)
    return joint_reference(ep.obs, frame, vel_gain)


def chunk_labels(actions: np.ndarray, reference: np.ndarray, chunk_length: int) -> np.ndarray:
    """`(T, chunk_length * 8)`: at step t the actions t .. t + chunk_length - 1 (the last one
    repeated past the demo's end: it ends at rest at the goal), their joint targets minus
    `reference[t]`, the gripper widths absolute, concatenated in time order."""
    t_len = actions.shape[0]
    idx = np.minimum(np.arange(t_len)[:, None] + np.arange(chunk_length)[None], t_len - 1)
    lab = np.array(actions[idx], dtype=np.float64)  # (T, k, 8)
    lab[..., :N_JOINTS] -= reference[:, None, :]
    return lab.reshape(t_len, -1)


def in_action_frame(
    episodes: Sequence[Episode],
    frame: str,
    vel_gain: np.ndarray | None = None,
    chunk_length: int = 1,
) -> list[Episode]:
    """The demos with the actions the members learn (`BcRnnTrainConfig.action_frame`).

    ``"absolute"``: unchanged. ``"joint_delta"``: the 7 joint targets minus the observed joint
    positions, ``a[:, :7] - obs[:, JOINT_POS]`` (rad). ``"joint_delta_vel"``: minus
    ``obs[:, JOINT_POS] + vel_gain * obs[:, JOINT_VEL]`` as well (`velocity_gain`).
    ``"command_delta"``: minus the previous executed command (`previous_commands`). The
    gripper width stays absolute. With `chunk_length` > 1 each step's label is the chunk of
    the next actions, all relative to that step's reference (`chunk_labels`).
    """
    if frame == "absolute" and chunk_length == 1:
        return list(episodes)
    if frame != "absolute":
        _check_layout(episodes, frame)
    out = []
    for ep in episodes:
        ref = frame_reference(ep, frame, vel_gain)
        out.append(dataclasses.replace(ep, actions=chunk_labels(ep.actions, ref, chunk_length)))
    return out


@dataclass(frozen=True)
class Normaliser:
    """Per-dimension z-score statistics (float64), std floored at `std_floor`."""

    obs_mean: np.ndarray  # (D,)
    obs_std: np.ndarray  # (D,)
    act_mean: np.ndarray  # (A,)
    act_std: np.ndarray  # (A,)

    @classmethod
    def fit(cls, episodes: Sequence[Episode], std_floor: float) -> Normaliser:
        obs = np.concatenate([ep.obs for ep in episodes], axis=0)
        act = np.concatenate([ep.actions for ep in episodes], axis=0)
        return cls(
            obs_mean=obs.mean(axis=0),
            obs_std=np.maximum(obs.std(axis=0), std_floor),
            act_mean=act.mean(axis=0),
            act_std=np.maximum(act.std(axis=0), std_floor),
        )


@dataclass(frozen=True)
class SequenceData:
    """Normalised steps of some demos, flattened, with every window's start and demo end.

    Attributes:
        obs: `(N, D)` float32 normalised observations of all steps.
        act: `(N, A)` float32 normalised actions.
        starts: `(W,)` flat index of each window's first step.
        ends: `(W,)` flat index one past the last step of the window's demo.
        episode_of_window: `(W,)` index (into the demos given) of each window's demo.
    """

    obs: np.ndarray
    act: np.ndarray
    starts: np.ndarray
    ends: np.ndarray
    episode_of_window: np.ndarray

    @classmethod
    def build(cls, episodes: Sequence[Episode], norm: Normaliser) -> SequenceData:
        lengths = np.array([ep.length for ep in episodes], dtype=np.int64)
        offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
        obs = np.concatenate([ep.obs for ep in episodes], axis=0)
        act = np.concatenate([ep.actions for ep in episodes], axis=0)
        obs_n = ((obs - norm.obs_mean) / norm.obs_std).astype(np.float32)
        act_n = ((act - norm.act_mean) / norm.act_std).astype(np.float32)
        starts = np.concatenate([o + np.arange(n) for o, n in zip(offsets, lengths)])
        ends = np.repeat(offsets + lengths, lengths)
        which = np.repeat(np.arange(len(episodes)), lengths)
        return cls(obs_n, act_n, starts.astype(np.int64), ends.astype(np.int64), which)

    @property
    def n_windows(self) -> int:
        return int(self.starts.shape[0])

    def windows_of(self, episode_indices: np.ndarray) -> np.ndarray:
        """`(W_m,)` window indices whose demo is in `episode_indices`."""
        return np.flatnonzero(np.isin(self.episode_of_window, episode_indices))

    def gather(
        self, windows: np.ndarray, seq_length: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """obs `(B, L, D)`, act `(B, L, A)`, mask `(B, L)` float32 (1 inside the demo)."""
        steps = self.starts[windows, None] + np.arange(seq_length)[None, :]
        inside = steps < self.ends[windows, None]
        idx = np.minimum(steps, self.ends[windows, None] - 1)
        return self.obs[idx], self.act[idx], inside.astype(np.float32)


def member_rng(seed: int, member: int) -> np.random.Generator:
    """Member `member`'s numpy generator (its subset and its batch order)."""
    return np.random.default_rng([seed, member])


def member_torch_seed(seed: int, member: int) -> int:
    """Member `member`'s torch seed (its initial weights)."""
    return int(np.random.SeedSequence([seed, member, 1]).generate_state(1)[0])


def member_subset(n_demos: int, fraction: float, rng: np.random.Generator) -> np.ndarray:
    """Sorted indices of a random `fraction` of `n_demos` demos (at least one)."""
    k = max(1, round(fraction * n_demos))
    return np.sort(rng.choice(n_demos, size=min(k, n_demos), replace=False))


class BatchStream:
    """Batches of window indices: shuffled passes over a member's windows, reshuffled each
    pass (a data loader with ``shuffle=True`` that never stops)."""

    def __init__(self, windows: np.ndarray, batch_size: int, rng: np.random.Generator) -> None:
        if windows.size == 0:
            raise ValueError("a member has no training windows (its subset is empty)")
        self.windows = windows
        self.batch_size = batch_size
        self.rng = rng
        self._order = rng.permutation(windows)
        self._pos = 0

    def next(self) -> np.ndarray:
        """`(batch_size,)` window indices."""
        out = []
        need = self.batch_size
        while need > 0:
            if self._pos >= self._order.size:
                self._order = self.rng.permutation(self.windows)
                self._pos = 0
            take = self._order[self._pos : self._pos + need]
            self._pos += take.size
            need -= take.size
            out.append(take)
        return np.concatenate(out)


def arrays_sha256(episodes: Sequence[Episode]) -> str:
    """Hex sha256 of the demos' names, observations and actions (identity without a file)."""
    digest = hashlib.sha256()
    for ep in episodes:
        digest.update(ep.name.encode())
        digest.update(np.ascontiguousarray(ep.obs, dtype=np.float64).tobytes())
        digest.update(np.ascontiguousarray(ep.actions, dtype=np.float64).tobytes())
    return digest.hexdigest()
