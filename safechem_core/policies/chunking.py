"""Executing action chunks per member and per env (numpy; no torch).

A chunk policy returns H actions per call. Each member (or sample) executes its own chunks,
so that the variance is taken across members on the step each of them would execute, the
quantity the shield thresholds (paper Eq. 2 on the executed action).
"""

from __future__ import annotations

import math

import numpy as np

from .config import ChunkExecution


class ChunkExecutor:
    """Per-member, per-env chunk buffers for `n_members` members.

    Call `due()` for the envs that need a new chunk this step, `push(envs, chunks)` with
    their chunks `(M, len(envs), H, A)`, then `pop()` for the executed actions `(M, n_envs,
    A)`. `reset(mask=m)` empties the buffers of the envs in `m` (a new episode).
    """

    def __init__(self, config: ChunkExecution, n_members: int) -> None:
        self.config = config
        self.n_members = int(n_members)
        self.n_envs = 0
        self._acc: np.ndarray | None = None  # (M, n, H, A) weighted sums / queued actions
        self._weight = np.zeros((n_members, 0, 0))  # (M, n, H) weights (0: empty slot)
        self._age = np.zeros(0, dtype=np.int64)  # receding: steps executed from the chunk
        self._horizon = 0

    def reset(self, n_envs: int | None = None, mask: np.ndarray | None = None) -> None:
        """Empty every env's buffers (resizing to `n_envs`), or those of the envs in `mask`."""
        if n_envs is not None:
            self.n_envs = int(n_envs)
            self._acc = None  # sized at the first chunk (H is the policy's)
            self._age = np.zeros(self.n_envs, dtype=np.int64)
            return
        m = np.ones(self.n_envs, bool) if mask is None else np.asarray(mask, dtype=bool)
        if self._acc is not None:
            self._acc[:, m] = 0.0
            self._weight[:, m] = 0.0
        self._age[m] = 0

    def due(self) -> np.ndarray:
        """`(k,)` indices of the envs that need a new chunk this step."""
        if self._acc is None or self.config.mode == "temporal_ensemble":
            return np.arange(self.n_envs)
        per_chunk = self.config.n_action_steps or self._horizon
        empty = self._weight[0, :, 0] == 0.0
        return np.flatnonzero(empty | (self._age >= per_chunk))

    def push(self, envs: np.ndarray, chunks: np.ndarray) -> None:
        """Add the chunks `(M, len(envs), H, A)` just predicted for `envs`."""
        m, _, h, a = chunks.shape
        if self._acc is None:
            self._horizon = h
            if self.config.mode == "receding_horizon" and (self.config.n_action_steps or h) > h:
                raise ValueError(
                    f"action_chunk.n_action_steps={self.config.n_action_steps} exceeds the "
                    f"policy's chunk length H={h}. Fix: use n_action_steps <= {h}"
                )
            self._acc = np.zeros((m, self.n_envs, h, a))
            self._weight = np.zeros((m, self.n_envs, h))
        elif h != self._horizon:
            raise ValueError(
                f"the policy returned a chunk of {h} actions, earlier ones had {self._horizon}. "
                "Fix: return chunks of one length H"
            )
        if self.config.mode == "receding_horizon":
            self._acc[:, envs] = chunks
            self._weight[:, envs] = 1.0
            self._age[envs] = 0
            return
        # temporal ensembling: older predictions weigh exp(m) more per step of age; scaling
        # the whole buffer before adding keeps every weight within exp(m H) (no underflow)
        gain = math.exp(self.config.temporal_decay)
        self._acc[:, envs] = self._acc[:, envs] * gain + chunks
        self._weight[:, envs] = self._weight[:, envs] * gain + 1.0

    def pop(self) -> np.ndarray:
        """The executed actions `(M, n_envs, A)`; advances every env by one step."""
        assert self._acc is not None, "push() a chunk before pop()"
        if self.config.mode == "receding_horizon":
            step = np.minimum(self._age, self._horizon - 1)
            out = self._acc[:, np.arange(self.n_envs), step].copy()
            self._age += 1
            return out
        w = self._weight[:, :, 0]
        out = self._acc[:, :, 0] / w[..., None]
        # shift every env's buffer by one step: the next step's predictions move to slot 0
        self._acc[:, :, :-1] = self._acc[:, :, 1:]
        self._acc[:, :, -1] = 0.0
        self._weight[:, :, :-1] = self._weight[:, :, 1:]
        self._weight[:, :, -1] = 0.0
        return out
