"""Policies shaped like LeRobot's, called with no glue beyond naming the observation keys.

The shape this adapter relies on (LeRobot's public policy interface; no LeRobot code here):
``reset()`` clears the policy's queues at an episode start; ``predict_action_chunk(batch)``
returns `(B, H, A)` from a dict of tensors; ``select_action(batch)`` returns `(B, A)` and runs
the policy's own chunk queue; ``config_class`` and ``name`` identify it. The batch is built
from the 29-D observation by `observation_keys` (batch key -> layout blocks, concatenated in
order), each a float32 `(B, width)` tensor on the policy's device.

Two ways to call it:

* ``predict_action_chunk`` (default): the adapter executes the chunks (`ChunkExecution`), per
  env and member, so a masked reset restarts exactly that env. The chunk must depend on the
  batch only (true of ACT; a policy stacking an observation history it filled in
  `select_action` needs the other way).
* ``select_action``: the policy's own queue decides; since `reset()` clears the whole batch,
  each row gets a shallow copy of the policy (parameters shared; `reset()` gives each copy its
  own queues), called with a batch of one.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..layout import OBS_SLICES
from .members import to_numpy


def build_batch(obs: np.ndarray, keys: dict[str, list[str]], device: str) -> dict[str, Any]:
    """The LeRobot batch of `obs` `(B, 29)`: each key a float32 `(B, width)` tensor."""
    import torch

    return {
        key: torch.as_tensor(
            np.concatenate([obs[:, OBS_SLICES[b]] for b in blocks], axis=1),
            dtype=torch.float32,
            device=device,
        )
        for key, blocks in keys.items()
    }


class LeRobotMember:
    """One LeRobot-shaped policy as a `Member` (same call convention; see the module doc).

    Args:
        policy: has ``reset()``, ``select_action(batch)``, ``predict_action_chunk(batch)``.
        observation_keys: batch key -> observation blocks.
        call: ``"predict_action_chunk"`` or ``"select_action"``.
        device: where the batch tensors go.
        deterministic: put the policy in eval mode (False: leave its mode as given).
        what: how errors name it.
    """

    sampled = False

    def __init__(
        self,
        policy: Any,
        *,
        observation_keys: dict[str, list[str]],
        call: str,
        device: str = "cpu",
        deterministic: bool = True,
        what: str,
    ) -> None:
        missing = [m for m in ("reset", call) if not callable(getattr(policy, m, None))]
        if missing:
            raise ConfigError(
                f"{what} ({type(policy).__name__}) has no {', '.join(missing)}; "
                "interface='lerobot' needs reset() and "
                f"{call}(batch). Fix: use interface='callable' for a plain function or module"
            )
        self.policy = policy
        self.keys = observation_keys
        self.call = call
        self.device = device
        self.what = what
        self.torch = True
        self.owns_state = False
        self.name = str(getattr(policy, "name", type(policy).__name__))
        if deterministic and hasattr(policy, "eval"):
            policy.eval()
        self._copies: list[Any] = []
        self.n_rows = 0

    def _fresh_copy(self) -> Any:
        twin = copy.copy(self.policy)
        twin.reset()  # reassigns the queues on the copy, not on the shared original
        return twin

    def reset(self, n_rows: int | None = None, mask: np.ndarray | None = None) -> None:
        """Episode start for every row (resizing) or for the rows in `mask`."""
        if n_rows is not None:
            self.n_rows = int(n_rows)
            self.policy.reset()
            if self.call == "select_action":
                self._copies = [self._fresh_copy() for _ in range(self.n_rows)]
            return
        if self.call == "select_action":
            for i in np.flatnonzero(np.asarray(mask, dtype=bool)):
                self._copies[i].reset()

    def __call__(
        self, obs: np.ndarray, rows: np.ndarray, noise: np.ndarray | None = None
    ) -> np.ndarray:
        """Chunks `(r, H, A)` (predict_action_chunk) or actions `(r, A)` (select_action)."""
        import torch

        with torch.inference_mode():
            if self.call == "predict_action_chunk":
                batch = build_batch(obs, self.keys, self.device)
                return to_numpy(self.policy.predict_action_chunk(batch), f"{self.what}'s chunk")
            out = []
            for j, row in enumerate(rows):
                batch = build_batch(obs[j : j + 1], self.keys, self.device)
                act = to_numpy(self._copies[int(row)].select_action(batch), f"{self.what}'s action")
                out.append(act.reshape(-1))
            return np.stack(out)
