"""The GMM action head of robomimic's BC-RNN: parameter split, negative log-likelihood, actions.

The head's raw output per step is ``[means (K*A) | raw scales (K*A) | logits (K)]``; the
standard deviation is ``softplus(raw) + min_std`` (robomimic's ``std_activation="softplus"``
with ``min_std``). Actions are in normalised units (z-scores); the means are not tanh-squashed
because z-scored actions are not bounded to [-1, 1] as robomimic's min-max-normalised ones are.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

_LOG_2PI = math.log(2.0 * math.pi)


def head_width(n_modes: int, action_dim: int) -> int:
    """Raw head outputs per step: 2 * K * A + K."""
    return 2 * n_modes * action_dim + n_modes


def split_head(
    raw: torch.Tensor, n_modes: int, action_dim: int, min_std: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """`(..., 2KA + K)` -> means `(..., K, A)`, std `(..., K, A)` (> 0), logits `(..., K)`."""
    ka = n_modes * action_dim
    lead = raw.shape[:-1]
    means = raw[..., :ka].reshape(*lead, n_modes, action_dim)
    std = F.softplus(raw[..., ka : 2 * ka]).reshape(*lead, n_modes, action_dim) + min_std
    logits = raw[..., 2 * ka :]
    return means, std, logits


def inference_columns(n_modes: int, action_dim: int) -> torch.Tensor:
    """The head's output columns inference reads: the means and the logits, not the scales.

    An estimator keeps only these columns of the head's weights, so its head GEMM skips the
    K * A scale outputs (nearly half the head) and `split_means_logits` splits the result.
    """
    ka = n_modes * action_dim
    return torch.cat([torch.arange(ka), torch.arange(2 * ka, 2 * ka + n_modes)])


def split_means_logits(
    raw: torch.Tensor, n_modes: int, action_dim: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """`(..., KA + K)` (the `inference_columns`) -> means `(..., K, A)`, logits `(..., K)`."""
    ka = n_modes * action_dim
    return raw[..., :ka].reshape(*raw.shape[:-1], n_modes, action_dim), raw[..., ka:]


def gmm_nll(
    means: torch.Tensor, std: torch.Tensor, logits: torch.Tensor, target: torch.Tensor
) -> torch.Tensor:
    """Negative log-likelihood `(...)` of `target` `(..., A)` under the mixture.

    -log sum_k softmax(logits)_k prod_i N(target_i; means[k, i], std[k, i]^2).
    """
    z = (target.unsqueeze(-2) - means) / std
    log_comp = -0.5 * (z * z + _LOG_2PI) - torch.log(std)
    log_mix = torch.log_softmax(logits, dim=-1) + log_comp.sum(dim=-1)
    return -torch.logsumexp(log_mix, dim=-1)


def best_mode_action(means: torch.Tensor, logits: torch.Tensor) -> torch.Tensor:
    """`(..., A)` the mean of the most likely component (ties: the lowest index)."""
    idx = logits.argmax(dim=-1, keepdim=True)  # (..., 1)
    gather = idx.unsqueeze(-1).expand(*means.shape[:-2], 1, means.shape[-1])
    return torch.gather(means, -2, gather).squeeze(-2)


def mixture_mean_action(means: torch.Tensor, logits: torch.Tensor) -> torch.Tensor:
    """`(..., A)` the mixture's mean: sum_k softmax(logits)_k means[k]."""
    weights = torch.softmax(logits, dim=-1).unsqueeze(-1)
    return (weights * means).sum(dim=-2)
