"""The network step of the batched estimator, one class per precision.

Both advance every member and every env by one step with one batched GEMM per LSTM layer and
one for the GMM head (no Python loop over members), keep the LSTM state between calls, and
return the head's output columns that inference reads (`gmm.inference_columns`):

* `Float32Stack`: the stacked weights as stored, `(M, in + H, 4H)`; the state rows are envs,
  ``z = [x | h]`` `(M, N, in + H)`. Exact: equals each member's own `nn.LSTM` to 1e-5.
* `Bfloat16Stack`: the weights in bfloat16 as `(M, 4H, K)`, and the state with envs as columns:
  oneDNN's bfloat16 batched GEMM is fastest in the `W @ z^T` orientation on CPU, and the gates
  come out contiguous per gate, so the element-wise LSTM update needs no transposed copy. Each
  GEMM reads one contiguous bfloat16 buffer ``[in, 1, 0.. | h_l]^T`` (layer 0's input is x,
  layer l's is h_{l-1}, the head's ``[h_top, 1, 0..]^T``; the input block with its "1" row
  padded to 16 rows): the bias is the weight column that meets the "1" row, so every GEMM is a
  plain `bmm` on a contiguous input (a `baddbmm` first broadcasts the bias into its output, +0.7
  ms per step at n_envs = 100; a strided view of a shared buffer costs 0.1-0.2 ms at n_envs =
  1). A new ``h_l`` is written where its layer and the next read it. The gate rows are reordered
  i, f, o, g so one sigmoid covers three gates. The products accumulate in float32 and are
  rounded to bfloat16; the gates and the cell state are float32, updated in place in buffers
  allocated at reset (a fresh 10 MB tensor per op costs page faults at n_envs = 100). The head
  is a bfloat16 GEMM too (its output, ~0.4 % relative rounding, is returned as float32). About
  half the memory traffic per step of float32, and AMX arithmetic where the CPU has it
  (bench/bench_ensemble.py).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import torch

from . import native
from .model import NetShape


class NetStack(Protocol):
    """What every precision's step class offers the estimator."""

    def reset(self, n_envs: int) -> None:
        """Zero state for `n_envs` envs (allocating the buffers for that many)."""

    def reset_envs(self, idx: torch.Tensor) -> None:
        """Zero the state of the envs `idx` (1-D index tensor)."""

    def step(self, x: torch.Tensor) -> torch.Tensor:
        """`x` `(N, obs_dim)` normalised -> the head's output `(M, N, P)` float32."""
        ...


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


@dataclass(frozen=True)
class NetParams:
    """The stacked parameters a step class is built from.

    Attributes:
        weights, biases: per layer, ``w{l}`` `(M, in + H, 4H)` and ``b{l}`` `(M, 4H)`.
        head_w, head_b: `(M, H, P)` and `(M, P)`, the head's columns the step computes.
    """

    weights: list[torch.Tensor]
    biases: list[torch.Tensor]
    head_w: torch.Tensor
    head_b: torch.Tensor

    def gate_rows_ifog(self, layer: int) -> tuple[torch.Tensor, torch.Tensor]:
        """`layer`'s ``[W_ih | W_hh]`` as rows `(M, 4H, in + H)` and its bias `(M, 4H)`, the
        gate rows reordered i, f, o, g (torch's are i, f, g, o): one sigmoid then covers the
        three contiguous sigmoid gates."""
        w, b = self.weights[layer], self.biases[layer]
        hd = w.shape[2] // 4
        order = [
            torch.arange(0, 2 * hd),
            torch.arange(3 * hd, 4 * hd),
            torch.arange(2 * hd, 3 * hd),
        ]
        perm = torch.cat(order).to(w.device)
        return w.transpose(1, 2)[:, perm], b[:, perm]


class Float32Stack:
    """The exact float32 step (module docstring); `shape`: the member network's sizes."""

    def __init__(self, shape: NetShape, params: NetParams):
        self.shape = shape
        self.w = [w.contiguous() for w in params.weights]
        self.b = [b.unsqueeze(1).contiguous() for b in params.biases]  # (M, 1, 4H)
        self.head_w = params.head_w.contiguous()
        self.head_b = params.head_b.unsqueeze(1).contiguous()  # (M, 1, P)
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
    """The bfloat16-weight step (module docstring); built as `Float32Stack`."""

    BLOCK = 16  # rows: an input block with its "1" row is padded to a multiple of this

    def __init__(self, shape: NetShape, params: NetParams):
        self.shape = shape
        # rows of each GEMM's input buffer before its own h: the input and its "1" row, padded
        self.in_rows = [self._padded(shape.in_dim(layer)) for layer in range(shape.n_layers)]
        self.w = []  # (M, 4H, in_rows + H) bfloat16
        for layer in range(shape.n_layers):
            w_t, b = params.gate_rows_ifog(layer)  # (M, 4H, in + H), (M, 4H)
            n_in = shape.in_dim(layer)
            self.w.append(self._with_bias(w_t[:, :, :n_in], b, w_t[:, :, n_in:]))
        head_w, head_b = params.head_w, params.head_b
        self.head_w = self._with_bias(head_w.transpose(1, 2), head_b)  # (M, P, H + 1 + 0..)
        self.z: list[torch.Tensor] = []  # per layer (M, in_rows + H, N) bfloat16, then the head's
        self.c: list[torch.Tensor] = []  # (M, H, N) float32
        self._gemm = torch.zeros(0)  # (M, 4H, N) bfloat16 scratch: a layer's GEMM
        self._gates = torch.zeros(0)  # (M, 4H, N) float32 scratch
        self._h = torch.zeros(0)  # (M, H, N) float32 scratch
        self._cells: list[Callable[[], None]] = []  # the fused update per layer, when built
        self._gemvs: list[Callable[[], None]] = []  # one env: the compiled GEMMs, layers + head
        self._head_out = torch.zeros(0)  # (M, P, 1) bfloat16, for the compiled head GEMM

    @classmethod
    def _padded(cls, n_in: int) -> int:
        return -(-(n_in + 1) // cls.BLOCK) * cls.BLOCK

    @classmethod
    def _with_bias(
        cls, w_in: torch.Tensor, bias: torch.Tensor, rest: torch.Tensor | None = None
    ) -> torch.Tensor:
        """``[w_in | bias | 0 ... | rest]`` in bfloat16: the bias in the column that meets the
        input buffer's "1" row."""
        m, out, n_in = w_in.shape
        cols = [w_in, bias.unsqueeze(2), w_in.new_zeros(m, out, cls._padded(n_in) - n_in - 1)]
        cols += [] if rest is None else [rest]
        return torch.cat(cols, dim=2).contiguous().to(torch.bfloat16)

    def _one_rows(self) -> list[int]:
        """Per buffer in `z`, the row that holds 1."""
        return [self.shape.in_dim(layer) for layer in range(self.shape.n_layers)] + [
            self.shape.hidden_dim
        ]

    def reset(self, n_envs: int) -> None:
        m, hd = self.w[0].shape[0], self.shape.hidden_dim
        dev = self.w[0].device
        rows = [n_in + hd for n_in in self.in_rows] + [self._padded(hd)]
        self.z = [torch.zeros(m, r, n_envs, device=dev, dtype=torch.bfloat16) for r in rows]
        for z, one in zip(self.z, self._one_rows()):
            z[:, one] = 1.0
        self.c = [torch.zeros(m, hd, n_envs, device=dev) for _ in self.w]
        self._gemm = torch.zeros(m, 4 * hd, n_envs, device=dev, dtype=torch.bfloat16)
        self._cells, self._gemvs = [], []
        if native.NATIVE is not None and dev.type == "cpu":
            for z, nxt, c in zip(self.z, self.z[1:], self.c):  # h: own rows, next's input
                h = [(z, (z.shape[1] - hd) * n_envs, z[0].numel()), (nxt, 0, nxt[0].numel())]
                self._cells.append(native.lstm_cell_call(self._gemm, m, hd * n_envs, c, h))
        # the torch update's float32 scratch, only where the fused one is not there
        n = 0 if self._cells else n_envs
        self._gates = torch.zeros(m, 4 * hd, n, device=dev)
        self._h = torch.zeros(m, hd, n, device=dev)
        if n_envs == 1 and dev.type == "cpu" and native.fast_bf16_gemv():
            self._head_out = torch.zeros(m, self.head_w.shape[1], 1, dtype=torch.bfloat16)
            self._gemvs = [native.gemv_bf16_call(w, z, self._gemm) for w, z in zip(self.w, self.z)]
            self._gemvs.append(native.gemv_bf16_call(self.head_w, self.z[-1], self._head_out))

    def reset_envs(self, idx: torch.Tensor) -> None:
        for z, one in zip(self.z, self._one_rows()):
            z[:, :, idx] = 0.0
            z[:, one, idx] = 1.0
        for c in self.c:
            c[:, :, idx] = 0.0

    def step(self, x: torch.Tensor) -> torch.Tensor:
        """`x` `(N, obs_dim)` normalised -> the head's output `(M, N, P)` float32."""
        hd, gates, h = self.shape.hidden_dim, self._gates, self._h
        self.z[0][:, : self.shape.obs_dim, :] = x.t()
        for layer, (w, z, c) in enumerate(zip(self.w, self.z, self.c)):
            # the only pass over the weights: a plain bmm on a contiguous input (the bias rides
            # on the "1" row; a baddbmm would first broadcast it into the output, and a strided
            # input view costs 0.1-0.2 ms at n_envs = 1); then float32 and in place
            if self._gemvs:  # one env: the compiled GEMM streams the weights faster
                self._gemvs[layer]()
            else:
                torch.bmm(w, z, out=self._gemm)
            if self._cells:  # the compiled fused update: h into z and the next layer's input
                self._cells[layer]()
                continue
            gates.copy_(self._gemm)
            sig, g = gates[:, : 3 * hd], gates[:, 3 * hd :]
            torch.sigmoid(sig, out=sig)
            torch.tanh(g, out=g)
            c.mul_(gates[:, hd : 2 * hd]).addcmul_(gates[:, :hd], g)  # f c + i g
            torch.tanh(c, out=h).mul_(gates[:, 2 * hd : 3 * hd])  # o tanh(c)
            z[:, -hd:, :] = h  # its own h for the next step
            self.z[layer + 1][:, :hd, :] = z[:, -hd:, :]  # the next layer's (or head's) input
        if self._gemvs:
            self._gemvs[-1]()
            raw = self._head_out
        else:
            raw = torch.bmm(self.head_w, self.z[-1])  # (M, P, N)
        return raw.float().transpose(1, 2)
