"""The network step of the batched estimator, one class per precision.

Both advance every member and every env by one step with one batched GEMM per LSTM layer and
one for the GMM head (no Python loop over members), keep the LSTM state between calls, and
return the head's output columns that inference reads (`gmm.inference_columns`):

* `Float32Stack`: the stacked weights as stored, `(M, in + H, 4H)`; the state rows are envs,
  ``z = [x | h]`` `(M, N, in + H)`. Exact: equals each member's own `nn.LSTM` to 1e-5.
* `Bfloat16Stack`: the weights in bfloat16 as `(M, 4H, K)`, and the state with envs as
  columns: oneDNN's bfloat16 batched GEMM is fastest in the `W @ z^T` orientation on CPU,
  and the gates come out contiguous per gate, so the element-wise LSTM update needs no
  transposed copy. Every layer's input and hidden state live in one bfloat16 buffer
  ``[x | h_0 | h_1 | ...]^T`` `(M, P + L H, N)` (P: the observation rows rounded up to 16), so
  layer l's GEMM reads the row range ``[h_{l-1} | h_l]`` in place and a new ``h_l`` is
  written once, where layer l and layer l + 1 both read it. The gate rows are reordered
  i, f, o, g so one sigmoid covers three gates. The products accumulate in float32 and are
  rounded to bfloat16 with the bias added; the gates and the cell state are float32,
  updated in place in buffers allocated at reset (a fresh 10 MB tensor per op costs page
  faults at n_envs = 100). The head is a bfloat16 GEMM too (its output, ~0.4 % relative
  rounding, is returned as float32). About half the memory traffic per step of float32, and
  AMX arithmetic where the CPU has it (bench/bench_ensemble.py).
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
    """The exact float32 step (module docstring).

    Args:
        shape: the member network's sizes.
        weights, biases: per layer, ``w{l}`` `(M, in + H, 4H)` and ``b{l}`` `(M, 4H)`.
        head_w, head_b: `(M, H, P)` and `(M, P)`, the head's columns the step computes.
    """

    def __init__(
        self,
        shape: NetShape,
        weights: list[torch.Tensor],
        biases: list[torch.Tensor],
        head_w: torch.Tensor,
        head_b: torch.Tensor,
    ):
        self.shape = shape
        self.w = [w.contiguous() for w in weights]
        self.b = [b.unsqueeze(1).contiguous() for b in biases]  # (M, 1, 4H)
        self.head_w = head_w.contiguous()
        self.head_b = head_b.unsqueeze(1).contiguous()  # (M, 1, P)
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
        """`x` `(N, obs_dim)` normalised -> the head's output `(M, N, P)` float32."""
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
        return torch.baddbmm(self.head_b, h, self.head_w)


class Bfloat16Stack:
    """The bfloat16-weight step (module docstring); the arguments are `Float32Stack`'s."""

    PAD = 16

    def __init__(
        self,
        shape: NetShape,
        weights: list[torch.Tensor],
        biases: list[torch.Tensor],
        head_w: torch.Tensor,
        head_b: torch.Tensor,
    ):
        self.shape = shape
        d0, hd = shape.obs_dim, shape.hidden_dim
        self.pad = -(-d0 // self.PAD) * self.PAD  # the observation rows, padded
        # gate rows i, f, o, g: one sigmoid covers the three contiguous sigmoid gates
        perm = torch.cat([torch.arange(0, 2 * hd), torch.arange(3 * hd, 4 * hd)])
        perm = torch.cat([perm, torch.arange(2 * hd, 3 * hd)]).to(weights[0].device)
        self.w: list[torch.Tensor] = []  # (M, 4H, K_l) bfloat16
        self.b: list[torch.Tensor] = []  # (M, 4H, 1) bfloat16
        for layer, (w, b) in enumerate(zip(weights, biases)):
            w_t = w.transpose(1, 2)[:, perm]  # (M, 4H, in + H)
            if layer == 0:  # zero columns for the padding rows of the observation
                w_t = torch.cat(
                    [nn.functional.pad(w_t[:, :, :d0], (0, self.pad - d0)), w_t[:, :, d0:]], dim=2
                )
            self.w.append(w_t.contiguous().to(torch.bfloat16))
            self.b.append(b[:, perm].unsqueeze(2).to(torch.bfloat16).contiguous())
        self.head_w = head_w.transpose(1, 2).contiguous().to(torch.bfloat16)  # (M, P, H)
        self.head_b = head_b.unsqueeze(2).contiguous().to(torch.bfloat16)  # (M, P, 1)
        # one state buffer ``[x | h_0 | ... | h_{L-1}]^T`` (M, pad + L H, N) bfloat16: layer l
        # reads its input and its own previous h as one contiguous row range of it
        self.z = torch.zeros(0)
        self.c: list[torch.Tensor] = []  # (M, H, N) float32
        self._gates = torch.zeros(0)  # (M, 4H, N) float32 scratch
        self._h = torch.zeros(0)  # (M, H, N) float32 scratch

    def _rows(self, layer: int) -> tuple[int, int]:
        """The rows of `z` that layer `layer` reads: its input, then its own previous h."""
        hd = self.shape.hidden_dim
        start = 0 if layer == 0 else self.pad + (layer - 1) * hd
        return start, self.pad + (layer + 1) * hd

    def reset(self, n_envs: int) -> None:
        m, hd, n_layers = self.w[0].shape[0], self.shape.hidden_dim, self.shape.n_layers
        dev = self.w[0].device
        self.z = torch.zeros(m, self.pad + n_layers * hd, n_envs, device=dev, dtype=torch.bfloat16)
        self.c = [torch.zeros(m, hd, n_envs, device=dev) for _ in range(n_layers)]
        self._gates = torch.zeros(m, 4 * hd, n_envs, device=dev)
        self._h = torch.zeros(m, hd, n_envs, device=dev)

    def reset_envs(self, idx: torch.Tensor) -> None:
        self.z[:, self.pad :, idx] = 0.0
        for c in self.c:
            c[:, :, idx] = 0.0

    def step(self, x: torch.Tensor) -> torch.Tensor:
        """`x` `(N, obs_dim)` normalised -> the head's output `(M, N, P)` float32."""
        hd, z, gates, h = self.shape.hidden_dim, self.z, self._gates, self._h
        z[:, : self.shape.obs_dim, :] = x.t()
        for layer in range(self.shape.n_layers):
            start, stop = self._rows(layer)
            # the only pass over the weights; then every element-wise op is float32 and in place
            gates.copy_(torch.baddbmm(self.b[layer], self.w[layer], z[:, start:stop, :]))
            sig, g = gates[:, : 3 * hd], gates[:, 3 * hd :]
            torch.sigmoid(sig, out=sig)
            torch.tanh(g, out=g)
            c = self.c[layer]
            c.mul_(gates[:, hd : 2 * hd]).addcmul_(gates[:, :hd], g)  # f c + i g
            torch.tanh(c, out=h).mul_(gates[:, 2 * hd : 3 * hd])  # o tanh(c)
            z[:, stop - hd : stop, :] = h
        raw = torch.baddbmm(self.head_b, self.head_w, z[:, stop - hd : stop, :])  # (M, P, N)
        return raw.float().transpose(1, 2)
