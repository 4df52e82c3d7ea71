"""Helpers for the ensemble tests: untrained random ensembles and synthetic datasets."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from safechem_core.datasets import Episode, write_robomimic  # noqa: E402
from safechem_core.ensemble.checkpoint import EnsembleCheckpoint  # noqa: E402
from safechem_core.ensemble.config import BcRnnTrainConfig, train_config  # noqa: E402
from safechem_core.ensemble.model import MemberNet, NetShape, stack_members  # noqa: E402


def make_members(shape: NetShape, n_members: int, seed: int = 0) -> list[MemberNet]:
    """`n_members` independently initialised member networks with non-trivial biases."""
    torch.manual_seed(seed)
    members = []
    for _ in range(n_members):
        net = MemberNet(shape)
        with torch.no_grad():
            for p in net.parameters():
                p.add_(0.3 * torch.randn_like(p))  # biases away from the default init
        members.append(net)
    return members


def random_checkpoint(
    n_members: int = 3,
    hidden: int = 16,
    layers: int = 2,
    modes: int = 3,
    seed: int = 0,
    obs_dim: int = 29,
    action_dim: int = 8,
) -> tuple[EnsembleCheckpoint, list[MemberNet]]:
    """An untrained ensemble checkpoint with random normalisation, and its member networks
    (`obs_dim`: the width the members read, 29 for raw observations)."""
    shape = NetShape(
        obs_dim=obs_dim, action_dim=action_dim, hidden_dim=hidden, n_layers=layers, n_modes=modes
    )
    members = make_members(shape, n_members, seed)
    tensors = stack_members(members)
    rng = np.random.default_rng(seed)
    tensors["obs_mean"] = torch.as_tensor(rng.normal(size=obs_dim), dtype=torch.float32)
    tensors["obs_std"] = torch.as_tensor(rng.uniform(0.5, 2.0, size=obs_dim), dtype=torch.float32)
    tensors["act_mean"] = torch.as_tensor(rng.normal(size=action_dim), dtype=torch.float32)
    tensors["act_std"] = torch.as_tensor(
        rng.uniform(0.1, 1.0, size=action_dim), dtype=torch.float32
    )
    cfg = train_config(
        "quick",
        n_members=n_members,
        hidden_dim=hidden,
        n_layers=layers,
        n_modes=modes,
        action_frame="absolute",
        features="raw",
        chunk_length=action_dim // 8,
    )
    meta = {
        "obs_dim": obs_dim,
        "action_dim": action_dim,
        "n_members": n_members,
        "dataset": {"path": "none"},
    }
    return EnsembleCheckpoint(config=cfg, tensors=tensors, meta=meta), members


def smooth_policy(seed: int = 0) -> Callable[[np.ndarray], np.ndarray]:
    """A known smooth map obs (T, 29) -> action (T, 8): tanh(W obs) + sin terms."""
    rng = np.random.default_rng(seed)
    w = rng.normal(size=(8, 29)) / np.sqrt(29)
    u = rng.normal(size=(8, 29)) / np.sqrt(29)

    def policy(obs: np.ndarray) -> np.ndarray:
        return np.tanh(obs @ w.T) + 0.3 * np.sin(obs @ u.T)

    return policy


def synthetic_episodes(
    n_demos: int, length: int, seed: int, policy: Callable[[np.ndarray], np.ndarray]
) -> list[Episode]:
    """Demos whose observations are random walks and whose action is `policy(obs)`."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n_demos):
        start = rng.normal(scale=0.7, size=29)
        obs = start + np.cumsum(rng.normal(scale=0.25, size=(length, 29)), axis=0)
        out.append(Episode(name=f"demo_{i}", obs=obs, actions=policy(obs)))
    return out


def write_synthetic(
    path: Path, n_demos: int = 60, length: int = 40, n_valid: int = 10, seed: int = 0
) -> tuple[Path, list[Episode]]:
    """A robomimic file of synthetic demos (the last `n_valid` in mask/valid)."""
    eps = synthetic_episodes(n_demos, length, seed, smooth_policy(seed))
    names = [e.name for e in eps]
    masks = {"train": names[: n_demos - n_valid], "valid": names[n_demos - n_valid :]}
    write_robomimic(path, eps, {"simulator": "synthetic", "task": "smooth"}, masks=masks)
    return path, eps


def has_loop(module: ModuleType, loop: str) -> bool:
    """Whether the compiled kernels can run their `loop` inner loops on this CPU."""
    before = module.kernel()
    try:
        module.select(loop)
    except ValueError:
        return False
    finally:
        module.select(before)
    return True


def tiny_train_config(**overrides: object) -> BcRnnTrainConfig:
    """A seconds-long training of the quick preset: 2 members of a 2 x 8 LSTM, 2 epochs of 3
    steps on 4 windows of 4 steps, in this process; `overrides` on top."""
    fields: dict[str, object] = {
        "hidden_dim": 8, "n_modes": 2, "n_members": 2, "epochs": 2, "steps_per_epoch": 3,
        "batch_size": 4, "seq_length": 4, "num_threads": 1, "strategy": "sequential",
    }  # fmt: skip
    fields.update(overrides)
    return train_config("quick", **fields)
