"""Calling one user policy on rows of the batch, whatever its shape.

A `Member` holds one policy and the per-row state the adapter keeps for it. A *row* is one
stream of decisions: an env for an ensemble member, one sample of one env for a sampled
policy. Three kinds of plain policy are told apart by what they define:

* stateless: ``policy(obs) -> action`` (or ``policy(obs, noise)`` for a sampled policy);
* recurrent, adapter-held state: ``policy.initial_state(n_rows) -> state`` and
  ``policy(obs, state) -> (action, state)`` (``policy(obs, noise, state)`` when sampled);
  `state` is an array / tensor or a tuple / list / dict of them, each with the rows on axis
  0; the adapter re-initialises the rows of envs that reset;
* recurrent, policy-held state: ``policy.reset(n_envs=None, mask=None)`` with the estimator
  convention; it is then always called on every row. A bare ``reset()`` is called when every
  env restarts; a partial reset is then an error naming the fix (it cannot restart one env).

LeRobot-shaped policies go through `safechem_core.policies.lerobot.LeRobotMember`.
"""

from __future__ import annotations

import inspect
import sys
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..layout import OBS_DIM


def is_torch_module(obj: Any) -> bool:
    """True for a `torch.nn.Module`, without importing torch when the user did not."""
    torch = sys.modules.get("torch")
    return torch is not None and isinstance(obj, torch.nn.Module)


def to_numpy(value: Any, what: str) -> np.ndarray:
    """A policy's output (array, tensor, list) as float64 numpy."""
    if hasattr(value, "detach"):
        value = value.detach().to("cpu").double().numpy()
    out = np.asarray(value, dtype=np.float64)
    if out.dtype == object:
        raise ValueError(f"{what} is not numeric ({type(value).__name__})")
    return out


def _index_state(state: Any, rows: np.ndarray) -> Any:
    if isinstance(state, tuple | list):
        return type(state)(_index_state(s, rows) for s in state)
    if isinstance(state, dict):
        return {k: _index_state(v, rows) for k, v in state.items()}
    if hasattr(state, "detach"):  # a tensor: index with a tensor on its device
        import torch

        return state[torch.as_tensor(rows, device=state.device)]
    return np.asarray(state)[rows]


def _assign_state(state: Any, rows: np.ndarray, value: Any) -> Any:
    """`state` with `rows` replaced by `value` (functional for tuples, in place for arrays)."""
    if isinstance(state, tuple | list):
        return type(state)(_assign_state(s, rows, v) for s, v in zip(state, value))
    if isinstance(state, dict):
        return {k: _assign_state(state[k], rows, value[k]) for k in state}
    if hasattr(state, "detach"):
        import torch

        state = state.clone()
        state[torch.as_tensor(rows, device=state.device)] = value.to(state.dtype)
        return state
    state = np.array(state, copy=True)
    state[rows] = value
    return state


class Member:
    """One policy called on rows of the batch (see the module docstring for the kinds).

    Args:
        policy: the user's policy.
        device: torch device of a module's inputs.
        sampled: the policy takes ``noise`` after the observation.
        deterministic: put a torch module in eval mode (an ensemble member: dropout or
            batch-norm statistics would make it non-deterministic); False leaves its mode as
            the user set it (a sampled policy: MC dropout stays on in train mode).
        what: how errors name it (``"member 2"``).
    """

    def __init__(
        self,
        policy: Any,
        *,
        device: str = "cpu",
        sampled: bool = False,
        deterministic: bool = True,
        what: str,
    ) -> None:
        if not callable(policy):
            raise ConfigError(
                f"{what} is a {type(policy).__name__}, not callable. Fix: pass a function "
                "obs -> action or a torch.nn.Module (or use interface='lerobot')"
            )
        self.policy = policy
        self.what = what
        self.sampled = sampled
        self.torch = is_torch_module(policy)
        self.device = device
        if self.torch and deterministic:
            policy.eval()
        self.functional = callable(getattr(policy, "initial_state", None))
        reset = getattr(policy, "reset", None)
        self.owns_state = (
            not self.functional
            and callable(reset)
            and "mask" in inspect.signature(reset).parameters
        )
        # a bare reset() (no mask) restarts the whole batch: honoured at full resets only
        self.batch_reset = not self.functional and not self.owns_state and callable(reset)
        self._state: Any = None
        self.n_rows = 0

    def reset(self, n_rows: int | None = None, mask: np.ndarray | None = None) -> None:
        """Fresh state for every row (resizing), or for the rows in `mask` `(n_rows,)`."""
        if n_rows is not None:
            self.n_rows = int(n_rows)
            if self.functional:
                self._state = self.policy.initial_state(self.n_rows)
            elif self.owns_state:
                self.policy.reset(n_envs=self.n_rows)
            elif self.batch_reset:
                self.policy.reset()
            return
        m = np.asarray(mask, dtype=bool)
        if not m.any():
            return
        if self.batch_reset:
            if not m.all():
                raise ConfigError(
                    f"{self.what} has reset() without a mask, which restarts every env, but "
                    f"only envs {np.flatnonzero(m).tolist()} of {len(m)} start a new episode. "
                    "Fix: give it reset(n_envs=None, mask=None), or initial_state(n) with the "
                    "state as an argument (or use interface='lerobot' for LeRobot policies)"
                )
            self.policy.reset()
        if self.functional:
            rows = np.flatnonzero(m)
            fresh = self.policy.initial_state(len(rows))
            self._state = _assign_state(self._state, rows, fresh)
        elif self.owns_state:
            self.policy.reset(mask=m)

    def _inputs(self, x: np.ndarray) -> Any:
        if not self.torch:
            return x
        import torch

        return torch.as_tensor(x, dtype=torch.float32, device=self.device)

    def __call__(
        self, obs: np.ndarray, rows: np.ndarray, noise: np.ndarray | None = None
    ) -> np.ndarray:
        """Actions `(r, 8)` or chunks `(r, H, 8)` of the `rows` (their observations `obs`)."""
        every = self.owns_state and len(rows) != self.n_rows
        if every:  # a policy-held state advances on every row: call it on all of them
            raise ConfigError(
                f"{self.what} keeps its own per-env state (reset(mask=...)) but was asked for "
                f"{len(rows)} of {self.n_rows} rows. Fix: give it initial_state(n) and take "
                "the state as an argument, or use action_chunk.mode='temporal_ensemble'"
            )
        args = [self._inputs(obs)]
        if self.sampled:
            args.append(self._inputs(noise) if noise is not None else None)
        if self.torch:
            import torch

            with torch.inference_mode():
                return self._call(args, rows)
        return self._call(args, rows)

    def _call(self, args: list[Any], rows: np.ndarray) -> np.ndarray:
        if self.functional:
            out, state = self.policy(*args, _index_state(self._state, rows))
            self._state = _assign_state(self._state, rows, state)
        else:
            out = self.policy(*args)
        return to_numpy(out, f"{self.what}'s output")


def check_obs(obs: Any, n_envs: int) -> np.ndarray:
    """`(n_envs, 29)` finite float64 observations, or a ValueError saying what is wrong."""
    x = np.asarray(obs, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != OBS_DIM:
        raise ValueError(
            f"obs has shape {x.shape}, expected (n_envs, {OBS_DIM}). Fix: pass the 29-D "
            "observations of every env stacked along axis 0"
        )
    if n_envs and x.shape[0] != n_envs:
        raise ValueError(
            f"obs holds {x.shape[0]} envs but the estimator was reset for {n_envs}. Fix: call "
            "reset(n_envs=...) when the number of envs changes"
        )
    if not np.all(np.isfinite(x)):
        raise ValueError("obs contains NaN or inf. Fix: check the simulator's state")
    return x
