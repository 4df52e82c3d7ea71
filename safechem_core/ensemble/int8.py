"""The ``int8`` precision: LSTM weights quantised to int8, one scale per gate row.

At one env (a robot's control loop) a step reads every weight once and uses it once, so the
step's time is the time to stream the weights: 118 MB in float32, 59 MB in bfloat16, 30 MB in
int8 for M = 15, 2 x 400 (bench/bench_ensemble.py). Each row of ``[W_ih | W_hh]`` (one gate
unit of one member) is quantised symmetrically, ``q = round(w / s)`` with
``s = max|w_row| / 127``; the bias stays float32. A layer's gates are then

    gates[m, n, r] = s[m, r] * sum_k q[m, r, k] * z[m, n, k] + b[m, r]

with float32 activations ``z = [input | h]`` and float32 accumulation, computed by the compiled
kernel (`safechem_core.ensemble.native`: C, AVX-512 where the CPU has it, OpenMP threads) for
up to `NATIVE_MAX_ENVS` envs, and otherwise, or where the kernels were not built, by a float32
`baddbmm` on the dequantised weights ``s * q`` (the same numbers to float32 rounding; tested).
The gates, cell state and head are float32; the element-wise update is the compiled fused one
where it is built (torch ops otherwise). The
quantisation moves the members' actions by a fraction of a percent of their scale (tested
against float32); thresholds are bound to it through the ``+int8`` suffix of the checkpoint
hash. This is the precision for one env (1.2 ms per step for M = 15, 2 x 400 on 2 cores);
with many envs the work is arithmetic, not bytes, and ``bfloat16`` (AMX) is the fast one.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from . import native
from .kernels import NetParams
from .model import NetShape

ALIGN = 32  # the kernel's K granularity: each layer's input rows are zero-padded to it
# above this many envs the kernel is compute-bound and the float32 GEMM on s q is faster
# (measured on 2 cores, M = 15, 2 x 400: 9.4 vs 13.8 ms at 16 envs, 19.7 vs 12.7 ms at 32)
NATIVE_MAX_ENVS = 16


def quantise_rows(w: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """`w` `(..., R, K)` float -> `q` int8 `(..., R, K)`, `s` float32 `(..., R)`, w ≈ s q."""
    s = w.abs().amax(dim=-1) / 127.0
    s = torch.where(s > 0, s, torch.ones_like(s))
    q = torch.round(w / s.unsqueeze(-1)).clamp_(-127, 127).to(torch.int8)
    return q.contiguous(), s.float().contiguous()


class Int8Stack:
    """The int8-weight step (module docstring); built as `Float32Stack`."""

    def __init__(self, shape: NetShape, params: NetParams):
        self.shape = shape
        self.q: list[torch.Tensor] = []  # (M, 4H, K_l) int8, K_l = in + H padded to ALIGN
        self.s: list[torch.Tensor] = []  # (M, 4H) float32
        self.b: list[torch.Tensor] = []  # (M, 4H) float32
        for layer in range(shape.n_layers):
            w_t, b = params.gate_rows_ifog(layer)  # (M, 4H, in + H), (M, 4H)
            w_t = torch.nn.functional.pad(w_t.float(), (0, -w_t.shape[2] % ALIGN))
            q, s = quantise_rows(w_t)
            self.q.append(q)
            self.s.append(s)
            self.b.append(b.float().contiguous())
        self.head_w = params.head_w.float().contiguous()  # (M, H, P)
        self.head_b = params.head_b.float().unsqueeze(1).contiguous()  # (M, 1, P)
        self._deq: list[torch.Tensor] = []  # (M, K_l, 4H) float32 s q, made when first needed
        self.z: list[torch.Tensor] = []  # (M, N, K_l) float32: [input | h | 0...]
        self.c: list[torch.Tensor] = []  # (M, N, H) float32
        self._gates = torch.zeros(0)  # (M, N, 4H) float32 scratch
        self._h = torch.zeros(0)  # (M, N, H) float32 scratch
        self._gemms: list[Callable[[], None]] = []  # the compiled GEMM per layer, when used
        self._cells: list[Callable[[], None]] = []  # the fused update per layer, when built

    def reset(self, n_envs: int) -> None:
        m, hd = self.q[0].shape[0], self.shape.hidden_dim
        dev = self.q[0].device
        self.z = [torch.zeros(m, n_envs, q.shape[2], device=dev) for q in self.q]
        self.c = [torch.zeros(m, n_envs, hd, device=dev) for _ in self.q]
        self._gates = torch.zeros(m, n_envs, 4 * hd, device=dev)
        self._h = torch.zeros(m, n_envs, hd, device=dev)
        built = native.NATIVE is not None and dev.type == "cpu"
        self._gemms, self._cells = [], []
        if built and n_envs <= NATIVE_MAX_ENVS:
            self._gemms = [
                native.gemm_int8_call(q, s, b, z, self._gates)
                for q, s, b, z in zip(self.q, self.s, self.b, self.z)
            ]
        if built:
            nxt = [*[(z, 0, z.shape[2]) for z in self.z[1:]], (self._h, 0, hd)]
            for layer, (z, c) in enumerate(zip(self.z, self.c)):
                own = (z, self.shape.in_dim(layer), z.shape[2])
                self._cells.append(
                    native.lstm_cell_call(self._gates, m * n_envs, hd, c, [own, nxt[layer]])
                )
        if not self._native and not self._deq:
            self._deq = [
                (q.float() * s.unsqueeze(2)).transpose(1, 2).contiguous()
                for q, s in zip(self.q, self.s)
            ]

    @property
    def _native(self) -> bool:
        """Whether the layers' GEMMs run in the compiled kernel (else the float32 GEMM)."""
        return bool(self._gemms)

    def reset_envs(self, idx: torch.Tensor) -> None:
        for layer, (z, c) in enumerate(zip(self.z, self.c)):
            z[:, idx, self.shape.in_dim(layer) :] = 0.0
            c[:, idx] = 0.0

    def step(self, x: torch.Tensor) -> torch.Tensor:
        """`x` `(N, obs_dim)` normalised -> the head's output `(M, N, P)` float32."""
        hd, gates, h = self.shape.hidden_dim, self._gates, self._h
        self.z[0][:, :, : self.shape.obs_dim] = x  # broadcast over members
        for layer, c in enumerate(self.c):
            if self._gemms:  # gates = s (q @ z) + b (module docstring)
                self._gemms[layer]()
            else:
                torch.baddbmm(
                    self.b[layer].unsqueeze(1), self.z[layer], self._deq[layer], out=gates
                )
            if self._cells:
                self._cells[layer]()  # h into this layer's z and the next's (or the head's)
                continue
            sig, g = gates[:, :, : 3 * hd], gates[:, :, 3 * hd :]
            torch.sigmoid(sig, out=sig)
            torch.tanh(g, out=g)
            c.mul_(gates[:, :, hd : 2 * hd]).addcmul_(gates[:, :, :hd], g)  # f c + i g
            torch.tanh(c, out=h).mul_(gates[:, :, 2 * hd : 3 * hd])  # o tanh(c)
            start = self.shape.in_dim(layer)
            self.z[layer][:, :, start : start + hd] = h
            if layer + 1 < len(self.c):
                self.z[layer + 1][:, :, :hd] = h
        return torch.baddbmm(self.head_b, h, self.head_w)
