"""The recurrent step of the batched estimator, one class per precision.

Both advance every member and every env by one step with one batched GEMM per LSTM layer
(no Python loop over members) and keep the LSTM state between calls:

* `Float32Stack`: the stacked weights as stored, `(M, in + H, 4H)`; the state rows are envs,
  ``z = [x | h]`` `(M, N, in + H)`. Exact: equals each member's own `nn.LSTM` to 1e-5.
* `Bfloat16Stack`: the weights in bfloat16 as `(M, 4H, K)` with K = in + H rounded up to a
  multiple of 16 (zero columns), and the state with envs as columns, ``z^T`` `(M, K, N)`,
  ``c^T`` `(M, H, N)`: oneDNN's bfloat16 batched GEMM is fastest in the `W @ z^T`
  orientation on CPU, and the gates come out contiguous per gate, so the element-wise LSTM
  update needs no transposed copy. The products accumulate in float32 and are rounded to
  bfloat16 with the bias added; the gates and the cell state are float32, the GEMM's input
  ``z^T`` is stored in bfloat16. About half the memory traffic per step
  (bench/bench_ensemble.py).
"""

from __future__ import annotations

import torch
from torch import nn

from .model import NetShape


def _gate_update(
    i: torch.Tensor, f: torch.Tensor, g: torch.Tensor, o: torch.Tensor, c: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    c_new = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
    return torch.sigmoid(o) * torch.tanh(c_new), c_new


def lstm_cell_step(
    z: torch.Tensor, w: torch.Tensor, b: torch.Tensor, c: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """One LSTM step for all members at once.

    Args:
        z: `(M, N, in + H)` the input and the previous hidden state, concatenated.
        w: `(M, in + H, 4H)`; b: `(M, 1, 4H)`.
        c: `(M, N, H)` previous cell state.

    Returns:
        `(h, c)`, each `(M, N, H)`.
    """
    i, f, g, o = torch.baddbmm(b, z, w).chunk(4, dim=-1)
    return _gate_update(i, f, g, o, c)


class Float32Stack:
    """The exact float32 step (module docstring)."""

    def __init__(self, shape: NetShape, weights: list[torch.Tensor], biases: list[torch.Tensor]):
        self.shape = shape
        self.w = [w.contiguous() for w in weights]
        self.b = [b.unsqueeze(1).contiguous() for b in biases]  # (M, 1, 4H)
        self.z: list[torch.Tensor] = []
        self.c: list[torch.Tensor] = []

    def reset(self, n_envs: int) -> None:
        """Zero state for `n_envs` envs."""
        m, h = self.w[0].shape[0], self.shape.hidden_dim
        dev = self.w[0].device
        self.z = [
            torch.zeros(m, n_envs, self.shape.in_dim(i) + h, device=dev)
            for i in range(self.shape.n_layers)
        ]
        self.c = [torch.zeros(m, n_envs, h, device=dev) for _ in range(self.shape.n_layers)]

    def reset_envs(self, idx: torch.Tensor) -> None:
        """Zero the state of the envs `idx` (1-D index tensor)."""
        for layer, (z, c) in enumerate(zip(self.z, self.c)):
            z[:, idx, self.shape.in_dim(layer) :] = 0.0
            c[:, idx] = 0.0

    def step(self, x: torch.Tensor) -> torch.Tensor:
        """`x` `(N, obs_dim)` normalised -> the top layer's `h` `(M, N, H)`."""
        d0, hd = self.shape.obs_dim, self.shape.hidden_dim
        self.z[0][:, :, :d0] = x  # broadcast over members
        h = self.z[0]  # n_layers >= 1: replaced in the loop
        for layer in range(self.shape.n_layers):
            z = self.z[layer]
            h, c = lstm_cell_step(z, self.w[layer], self.b[layer], self.c[layer])
            self.c[layer].copy_(c)
            z[:, :, self.shape.in_dim(layer) :] = h
            if layer + 1 < self.shape.n_layers:
                self.z[layer + 1][:, :, :hd] = h
        return h


class Bfloat16Stack:
    """The bfloat16-weight step (module docstring)."""

    PAD = 16

    def __init__(self, shape: NetShape, weights: list[torch.Tensor], biases: list[torch.Tensor]):
        self.shape = shape
        self.w = []
        for w in weights:  # (M, K, 4H) -> (M, 4H, K padded) bfloat16
            w_t = nn.functional.pad(w.transpose(1, 2), (0, -w.shape[1] % self.PAD))
            self.w.append(w_t.contiguous().to(torch.bfloat16))
        self.b = [b.unsqueeze(2).to(torch.bfloat16).contiguous() for b in biases]  # (M, 4H, 1)
        # z^T is kept in bfloat16: it is rounded to bfloat16 for the GEMM anyway
        self.z: list[torch.Tensor] = []  # (M, K padded, N) bfloat16
        self.c: list[torch.Tensor] = []  # (M, H, N) float32

    def reset(self, n_envs: int) -> None:
        m, h = self.w[0].shape[0], self.shape.hidden_dim
        dev = self.w[0].device
        self.z = [
            torch.zeros(m, w.shape[2], n_envs, device=dev, dtype=torch.bfloat16) for w in self.w
        ]
        self.c = [torch.zeros(m, h, n_envs, device=dev) for _ in self.w]

    def reset_envs(self, idx: torch.Tensor) -> None:
        for layer, (z, c) in enumerate(zip(self.z, self.c)):
            z[:, self.shape.in_dim(layer) :, idx] = 0.0
            c[:, :, idx] = 0.0

    def step(self, x: torch.Tensor) -> torch.Tensor:
        d0, hd = self.shape.obs_dim, self.shape.hidden_dim
        self.z[0][:, :d0, :] = x.t()
        h = self.c[0]  # n_layers >= 1: replaced in the loop
        for layer in range(self.shape.n_layers):
            z, start = self.z[layer], self.shape.in_dim(layer)
            gates = torch.baddbmm(self.b[layer], self.w[layer], z).float()  # (M, 4H, N)
            sig_if = torch.sigmoid(gates[:, : 2 * hd])  # gate order i, f, g, o
            c = sig_if[:, hd:] * self.c[layer] + sig_if[:, :hd] * torch.tanh(
                gates[:, 2 * hd : 3 * hd]
            )
            h = torch.sigmoid(gates[:, 3 * hd :]) * torch.tanh(c)
            self.c[layer].copy_(c)
            z[:, start : start + hd, :] = h
            if layer + 1 < self.shape.n_layers:
                self.z[layer + 1][:, :hd, :] = h
        return h.transpose(1, 2)  # (M, N, H)
