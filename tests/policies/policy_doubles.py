"""Tiny user policies of every supported shape, for the adapter tests (torch where needed)."""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np
import torch

from safechem_core.layout import ACTION_DIM, OBS_DIM


def linear_member(index: int, scale: float = 0.1) -> Any:
    """A plain numpy callable: member `index` of a seeded linear ensemble."""
    w = np.random.default_rng(index).normal(0.0, scale, (OBS_DIM, ACTION_DIM))
    return lambda obs: obs @ w


class MlpPolicy(torch.nn.Module):
    """A stateless torch module obs -> action."""

    def __init__(self, seed: int = 0) -> None:
        super().__init__()
        torch.manual_seed(seed)
        self.net = torch.nn.Sequential(
            torch.nn.Linear(OBS_DIM, 16), torch.nn.Tanh(), torch.nn.Linear(16, ACTION_DIM)
        )

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs)


class GruPolicy(torch.nn.Module):
    """A recurrent torch module with adapter-held state: initial_state + (obs, h) -> (a, h)."""

    def __init__(self, seed: int = 0) -> None:
        super().__init__()
        torch.manual_seed(seed)
        self.cell = torch.nn.GRUCell(OBS_DIM, 12)
        self.head = torch.nn.Linear(12, ACTION_DIM)

    def initial_state(self, n: int) -> torch.Tensor:
        return torch.zeros(n, 12)

    def forward(self, obs: torch.Tensor, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.cell(obs, h)
        return self.head(h), h


class CountingPolicy:
    """A recurrent numpy policy that keeps its own per-env state (reset(n_envs, mask))."""

    def __init__(self, gain: float) -> None:
        self.gain = gain
        self.t = np.zeros(0)

    def reset(self, n_envs: int | None = None, mask: np.ndarray | None = None) -> None:
        if n_envs is not None:
            self.t = np.zeros(n_envs)
        elif mask is not None:
            self.t[mask] = 0.0

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        self.t += 1.0
        return obs[:, :ACTION_DIM] * self.gain + 0.01 * self.t[:, None]


class GaussianPolicy(torch.nn.Module):
    """A stochastic torch policy with explicit noise: (obs, noise) -> mean + std * noise."""

    def __init__(self) -> None:
        super().__init__()
        torch.manual_seed(3)
        self.mean = torch.nn.Linear(OBS_DIM, ACTION_DIM)
        self.log_std = torch.nn.Parameter(torch.full((ACTION_DIM,), -3.0))

    def forward(self, obs: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        return self.mean(obs) + self.log_std.exp() * noise


class GlobalRngPolicy(torch.nn.Module):
    """A stochastic policy drawing from torch's global generator (e.g. diffusion noise)."""

    def __init__(self) -> None:
        super().__init__()
        torch.manual_seed(5)
        self.lin = torch.nn.Linear(OBS_DIM, ACTION_DIM)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.lin(obs) + 0.05 * torch.randn(obs.shape[0], ACTION_DIM)


class DropoutPolicy(torch.nn.Module):
    """MC dropout: left in train mode, every call draws new masks from torch's generator."""

    def __init__(self) -> None:
        super().__init__()
        torch.manual_seed(9)
        self.net = torch.nn.Sequential(
            torch.nn.Linear(OBS_DIM, 32), torch.nn.Dropout(0.2), torch.nn.Linear(32, ACTION_DIM)
        )

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs)


class FakeConfig:
    """Stands in for a LeRobot config class."""

    chunk_size = 5
    n_action_steps = 3


class LeRobotShaped(torch.nn.Module):
    """ACT-like: reset(), predict_action_chunk(batch), select_action(batch) with a queue."""

    config_class = FakeConfig
    name = "fake_act"

    def __init__(self, seed: int = 0, noise: float = 0.0) -> None:
        super().__init__()
        torch.manual_seed(seed)
        self.lin = torch.nn.Linear(9 + 3, ACTION_DIM * FakeConfig.chunk_size)
        self.noise = noise
        self.reset()

    def reset(self) -> None:
        self._queue: deque[torch.Tensor] = deque(maxlen=FakeConfig.n_action_steps)

    def predict_action_chunk(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        x = torch.cat([batch["observation.state"], batch["observation.environment_state"]], 1)
        chunk = self.lin(x).reshape(x.shape[0], FakeConfig.chunk_size, ACTION_DIM)
        if self.noise:
            chunk = chunk + self.noise * torch.randn(chunk.shape)
        return chunk

    def select_action(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        if not self._queue:
            chunk = self.predict_action_chunk(batch)[:, : FakeConfig.n_action_steps]
            self._queue.extend(chunk.transpose(0, 1))
        return self._queue.popleft()


LEROBOT_KEYS = {
    "observation.state": ["joint_pos", "gripper"],
    "observation.environment_state": ["object_pos"],
}


def lerobot_member(index: int) -> LeRobotShaped:
    """A factory for ``policy-ensemble`` with interface='lerobot'."""
    return LeRobotShaped(seed=index)


def noisy_lerobot() -> LeRobotShaped:
    """A factory for ``sampled-policy`` with a LeRobot-shaped stochastic policy."""
    return LeRobotShaped(seed=7, noise=0.02)
