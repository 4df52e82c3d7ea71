"""The ``bc-rnn-ensemble`` estimator: M BC-RNN members advanced in one batched computation.

Per control step, for all members and envs at once: normalise the observation, one batched
GEMM per LSTM layer over the member dimension (`safechem_core.ensemble.kernels`: float32 or
bfloat16 weights; `safechem_core.ensemble.int8`: int8 weights), one for the GMM head, then
each member's action (the mean of its most likely component, or the mixture mean),
de-normalised to the env's units (plus the observed joint positions for a checkpoint trained
with ``action_frame="joint_delta"``, plus the velocity term too for ``"joint_delta_vel"``;
plus each env's previous command for ``"command_delta"``, which the estimator keeps: the
ensemble's mean action of the step before, or what `observe_command` was told was executed).
A checkpoint trained on action chunks (``chunk_length`` k > 1) predicts the next k actions per
step; each member executes the temporal ensemble of every prediction made for the step (ACT's
weights, `BcRnnEnsembleConfig.chunk_decay`), and the variance is taken on those executed
actions.
The members read the checkpoint's declared features of the observation
(`safechem_core.ensemble.features`), computed here exactly as in training. No Python loop
over members.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from ..errors import ConfigError
from ..interfaces import EstimatorOutput, UncertaintyEstimator
from ..layout import GRIPPER_ACTION, JOINT_POS, N_JOINTS
from ..schemas import EstimatorIdentity
from ..settings import settings_model
from ..uncertainty import ensemble_variance
from ._device import resolve_device
from .checkpoint import EnsembleCheckpoint, load_checkpoint
from .config import ActionMode, BcRnnEnsembleConfig, BcRnnEnsembleSettings, Precision
from .data import command_features, joint_reference
from .features import features, needs_previous_joints
from .gmm import best_mode_action, inference_columns, mixture_mean_action, split_means_logits
from .int8 import Int8Stack
from .kernels import Bfloat16Stack, Float32Stack, NetParams, NetStack
from .model import NetShape
from .readout import gripper_vote

STACKS: dict[str, Callable[[NetShape, NetParams], NetStack]] = {
    "float32": Float32Stack,
    "bfloat16": Bfloat16Stack,
    "int8": Int8Stack,
}


def _members_used(n_members: int | None, total: int) -> int:
    """The number of members to use (the model checks the other settings; this one needs
    the checkpoint)."""
    k = total if n_members is None else n_members
    if not 1 <= k <= total:
        raise ConfigError(
            f"n_members=members={n_members} but the checkpoint holds {total} members. Fix: "
            f"choose 1..{total} (the first k are used)."
        )
    return k


class BcRnnEnsemble(UncertaintyEstimator):
    """An ensemble of BC-RNN-GMM policies as an `UncertaintyEstimator`.

    Args:
        checkpoint: the trained ensemble (`EnsembleCheckpoint`).
        content_hash: the checkpoint file's content hash.
        settings: the run-time settings (`BcRnnEnsembleSettings`, or a `BcRnnEnsembleConfig`;
            None: validated from `fields`): n_members (alias members), device, action_mode,
            hidden_reset, precision (bfloat16 / int8 timings: bench/bench_ensemble.py),
            chunk_decay, num_threads. The model is their one source of defaults and bounds.
        **fields: the settings by name, e.g. ``members=5, device="cpu"``; an unknown name is a
            `ConfigError` naming it.

    Attributes:
        settings: the validated `BcRnnEnsembleSettings` (``self.config`` is the checkpoint's
            training config).
        identity: the `EstimatorIdentity` thresholds bind to (content hash, members used,
            precision, action mode, hidden reset, features): thresholds calibrated for one
            variant must not be used with another, their variances differ.
        estimator_key: ``identity.key()``, the string form (content hash suffixed with
            ``+members=k``, ``+mixture_mean``, ``+bfloat16`` / ``+int8``, ``+hidden_reset=``
            where not the default), which older thresholds files store alone
            (``checkpoint_hash``, its deprecated alias, reads it).
    """

    def __init__(
        self,
        checkpoint: EnsembleCheckpoint,
        content_hash: str,
        settings: BcRnnEnsembleSettings | None = None,
        **fields: Any,
    ) -> None:
        self.settings: BcRnnEnsembleSettings = settings_model(
            BcRnnEnsembleSettings, settings, fields, "BcRnnEnsemble"
        )
        cfg = self.settings
        if cfg.num_threads is not None:
            torch.set_num_threads(cfg.num_threads)
        total = checkpoint.n_members
        k = _members_used(cfg.n_members, total)
        precision = cfg.precision
        self.precision: Precision = precision
        self.device = resolve_device(cfg.device)
        self.shape = checkpoint.shape
        self.config = checkpoint.config
        self.meta = checkpoint.meta
        self.n_members = k
        self.chunk_length = int(checkpoint.config.chunk_length)
        self.action_dim = self.shape.action_dim // self.chunk_length
        self.chunk_decay = float(cfg.chunk_decay)
        # the weight of a prediction made a steps before the step it is executed at
        self._chunk_weights = np.exp(self.chunk_decay * np.arange(self.chunk_length))
        action_mode = cfg.action_mode
        self.action_mode: ActionMode = action_mode
        hidden_reset = cfg.hidden_reset
        if hidden_reset == "seq_length":
            self.hidden_reset: int | None = checkpoint.config.seq_length
        elif hidden_reset == "never":
            self.hidden_reset = None
        else:
            self.hidden_reset = int(hidden_reset)
        self.content_hash = content_hash
        self.identity = EstimatorIdentity(
            content_hash=content_hash,
            members=k,
            n_members_total=total,
            precision=precision,
            action_mode=action_mode,
            hidden_reset=self.hidden_reset,
            seq_length=checkpoint.config.seq_length,
            features=str(checkpoint.config.features),
            chunk_decay=self.chunk_decay if self.chunk_length > 1 else None,
            gripper_vote_m=cfg.gripper_vote_m,
        )
        self.estimator_key = self.identity.key()
        t = checkpoint.tensors
        dev = self.device
        layers = range(self.shape.n_layers)
        stack = STACKS[precision]
        cols = inference_columns(self.shape.n_modes, self.shape.action_dim)
        params = NetParams(
            [t[f"w{i}"][:k].to(dev) for i in layers],
            [t[f"b{i}"][:k].to(dev) for i in layers],
            t["head_w"][:k, :, cols].to(dev),
            t["head_b"][:k, cols].to(dev),
        )
        self._stack = stack(self.shape, params)
        self._obs_mean = t["obs_mean"].to(dev)
        self._obs_std = t["obs_std"].to(dev)
        self._act_mean = t["act_mean"].to(dev)
        self._act_std = t["act_std"].to(dev)
        gain = t.get("act_vel_gain")
        self._vel_gain = None if gain is None else gain.double().numpy()
        #: the observation width `predict` takes (the features are computed from it)
        self.raw_obs_dim = int(self.meta.get("raw_obs_dim", self.shape.obs_dim))
        self.n_envs = 0
        self._steps = np.zeros(0, dtype=np.int64)  # steps since each env's last reset
        # command_delta: each env's previous command (NaN: a fresh episode, holding its posture)
        self._command = np.zeros((0, N_JOINTS))
        # finite-difference features: each env's joint positions at its previous step (NaN: none)
        self._prev_joints = np.zeros((0, N_JOINTS))
        # action chunks: per member and env, the weighted sum of the predictions made so far
        # for each of the next chunk_length steps, and the weights' sums
        self._ahead = np.zeros((k, 0, self.chunk_length, self.action_dim))
        self._ahead_w = np.zeros((0, self.chunk_length))

    # ------------------------------------------------------------------ construction

    @classmethod
    def load(
        cls,
        path: str | os.PathLike[str],
        settings: BcRnnEnsembleSettings | None = None,
        **fields: Any,
    ) -> BcRnnEnsemble:
        """Load a checkpoint file (verified; a bad file is a `CheckpointError`) with the
        settings as in the constructor (checked before the file is read)."""
        checked = settings_model(BcRnnEnsembleSettings, settings, fields, "BcRnnEnsemble.load")
        ckpt, digest = load_checkpoint(path)
        return cls(ckpt, digest, checked)

    @classmethod
    def from_config(cls, config: BcRnnEnsembleConfig) -> BcRnnEnsemble:
        """The registry's factory: ``create("estimator", "bc-rnn-ensemble", checkpoint=...)``
        (the same as ``BcRnnEnsemble.load(config.checkpoint, config)``)."""
        return cls.load(config.checkpoint, config)

    # ------------------------------------------------------------------ state

    def reset(self, n_envs: int | None = None, mask: np.ndarray | None = None) -> None:
        """Zero the LSTM state of all envs (resizing to `n_envs`), or of the envs in `mask`."""
        if mask is not None and n_envs is None:
            m = np.asarray(mask, dtype=bool)
            if m.shape != (self.n_envs,):
                raise ValueError(
                    f"reset mask has shape {m.shape}, expected ({self.n_envs},). Fix: pass one "
                    "bool per env, or call reset(n_envs=...) first."
                )
            if m.any():
                self._reset_hidden(m)
                self._command[m] = np.nan
                self._prev_joints[m] = np.nan
                self._ahead[:, m] = 0.0
                self._ahead_w[m] = 0.0
            return
        n = self.n_envs if n_envs is None else int(n_envs)
        if n < 1:
            raise ValueError(f"n_envs={n_envs}: need at least one env (call reset(n_envs=...)).")
        self._stack.reset(n)
        self._steps = np.zeros(n, dtype=np.int64)
        self._command = np.full((n, N_JOINTS), np.nan)
        self._prev_joints = np.full((n, N_JOINTS), np.nan)  # NaN: the env's first step
        self._ahead = np.zeros((self.n_members, n, self.chunk_length, self.action_dim))
        self._ahead_w = np.zeros((n, self.chunk_length))
        self.n_envs = n

    def _reset_hidden(self, mask: np.ndarray) -> None:
        """Zero the LSTM state of the envs in `mask` (their episodes go on)."""
        self._stack.reset_envs(torch.as_tensor(np.flatnonzero(mask), device=self.device))
        self._steps[mask] = 0

    def observe_command(self, command: np.ndarray) -> None:
        """Tell a ``command_delta`` ensemble the joint command each env executed this step
        (`(n_envs, >= 7)`, rad) where it was not the ensemble's mean action (an envelope
        clamped it, a backup or a replayed demo drove the robot); other frames ignore it."""
        c = np.asarray(command, dtype=np.float64)
        if c.ndim != 2 or c.shape[0] != self.n_envs or c.shape[1] < N_JOINTS:
            raise ValueError(
                f"command has shape {c.shape}, expected ({self.n_envs}, >= {N_JOINTS}). Fix: "
                "pass the executed action of every env, joint targets first."
            )
        self._command = c[:, :N_JOINTS].copy()

    # ------------------------------------------------------------------ inference

    def predict(self, obs: np.ndarray) -> EstimatorOutput:
        """One control step for every env.

        Args:
            obs: `(n_envs, 29)` observations in the env's units.

        Returns:
            `EstimatorOutput`: ``action`` `(n_envs, 8)` the ensemble mean, ``sigma2``
            `(n_envs, 8)` the per-component variance across members, ``member_actions``
            `(M, n_envs, 8)`; float64, de-normalised (rad, m), not clipped.
        """
        x = np.asarray(obs, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != self.raw_obs_dim:
            raise ValueError(
                f"obs has shape {x.shape}, expected (n_envs, {self.raw_obs_dim}). Fix: pass "
                "the 29-D observations of every env stacked along axis 0."
            )
        if not np.all(np.isfinite(x)):
            bad = np.argwhere(~np.isfinite(x))[0]
            raise ValueError(
                f"obs[{bad[0]}, {bad[1]}] is {x[bad[0], bad[1]]}; the estimator needs finite "
                "observations. Fix: check the simulator's state for that env."
            )
        if self.n_envs == 0:
            self.reset(n_envs=x.shape[0])
        elif x.shape[0] != self.n_envs:
            raise ValueError(
                f"obs holds {x.shape[0]} envs but the estimator was reset for {self.n_envs}. "
                "Fix: call reset(n_envs=...) when the number of envs changes."
            )
        if self.hidden_reset is not None:
            due = self._steps % self.hidden_reset == 0
            if due.any():
                self._reset_hidden(due)
        frame = self.config.action_frame
        # the transform the members trained on (with the step before's joints where it reads them)
        feats = features(self.config.features, x, self._previous_joints(x))
        if frame == "command_delta":
            fresh = np.isnan(self._command[:, 0])
            self._command[fresh] = x[fresh, JOINT_POS]
            ref = self._command
            feats = command_features(feats, x, ref)
        elif frame != "absolute":
            ref = joint_reference(x, frame, self._vel_gain)
        member_actions = self._step(torch.as_tensor(feats, dtype=torch.float32))
        self._steps += 1
        chunk = member_actions.astype(np.float64).reshape(
            self.n_members, x.shape[0], self.chunk_length, self.action_dim
        )
        if frame != "absolute":  # the members predict target - reference
            chunk[..., :N_JOINTS] += ref[None, :, None]
        a = chunk[:, :, 0] if self.chunk_length == 1 else self._temporal_ensemble(chunk)
        mean = a.mean(axis=0)
        if self.settings.gripper_vote_m is not None:
            cut = self.settings.gripper_vote_m
            mean[:, GRIPPER_ACTION] = gripper_vote(a[:, :, GRIPPER_ACTION], cut)
        if frame == "command_delta":
            self._command = mean[:, :N_JOINTS].copy()
        return EstimatorOutput(action=mean, sigma2=ensemble_variance(a), member_actions=a)

    def _previous_joints(self, x: np.ndarray) -> np.ndarray | None:
        """Each env's joint positions at its previous `predict` (its own at an episode's first
        step, as training reads a demo's first step), and remember this step's; None where the
        feature transform does not read them."""
        if not needs_previous_joints(self.config.features):
            return None
        q = x[:, JOINT_POS]
        fresh = np.isnan(self._prev_joints[:, 0])
        prev = np.where(fresh[:, None], q, self._prev_joints)
        self._prev_joints = q.copy()
        return prev

    def _temporal_ensemble(self, chunk: np.ndarray) -> np.ndarray:
        """Add this step's chunks `(M, N, k, A)` to the predictions pending for the next k
        steps; return each member's weighted mean for this step `(M, N, A)` and move on."""
        w = self._chunk_weights
        self._ahead += chunk * w[None, None, :, None]
        self._ahead_w += w[None, :]
        act = self._ahead[:, :, 0] / self._ahead_w[None, :, 0, None]
        self._ahead = np.roll(self._ahead, -1, axis=2)
        self._ahead[:, :, -1] = 0.0
        self._ahead_w = np.roll(self._ahead_w, -1, axis=1)
        self._ahead_w[:, -1] = 0.0
        return act

    @torch.inference_mode()
    def _step(self, obs: torch.Tensor) -> np.ndarray:
        """Advance every member and env one step; return `(M, N, A)` actions (env units)."""
        x = (obs.to(self.device) - self._obs_mean) / self._obs_std
        raw = self._stack.step(x)  # (M, N, KA + K): the head's means and logits
        means, logits = split_means_logits(raw, self.shape.n_modes, self.shape.action_dim)
        if self.action_mode == "best_mode":
            act = best_mode_action(means, logits)
        else:
            act = mixture_mean_action(means, logits)
        act = act * self._act_std + self._act_mean
        return act.cpu().numpy()
