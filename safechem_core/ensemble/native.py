"""The estimator's optional compiled kernels (`_native.c`, built by setup.py where a C compiler
is found): the int8-weight GEMM, one env's bfloat16 GEMM and the fused LSTM update. Where
they were not built, every caller computes the same numbers with torch ops, only slower;
`kernel()` says which is in use.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from types import ModuleType

import torch


def _load() -> ModuleType | None:
    try:
        return importlib.import_module("safechem_core.ensemble._native")
    except ImportError:
        return None


NATIVE = _load()


def kernel() -> str | None:
    """The compiled kernels' inner loops ('avx512' or 'generic'), or None where they were not
    built (no C compiler at install)."""
    return None if NATIVE is None else str(NATIVE.kernel())


def _address(t: torch.Tensor, offset: int = 0) -> int:
    return t.data_ptr() + offset * t.element_size()


def _module() -> ModuleType:
    if NATIVE is None:
        raise RuntimeError("the compiled kernels are not built (see setup.py)")
    return NATIVE


def _bound(fn: Callable[..., None], args: tuple[int, ...]) -> Callable[[], None]:
    """`fn(*args, n_threads)` as a call of no arguments, with torch's thread count then."""

    def call() -> None:
        fn(*args, torch.get_num_threads())

    return call


def lstm_cell_call(
    gates: torch.Tensor,
    rows: int,
    span: int,
    c: torch.Tensor,
    h: list[tuple[torch.Tensor, int, int]],
) -> Callable[[], None]:
    """A ready call of the fused LSTM update over buffers that outlive it (`_native.c`).

    Args:
        gates: each of `rows` rows holds the gate segments i, f, o, g of `span` values,
            consecutive (float32 or bfloat16, contiguous).
        c: `rows` rows of `span` float32 values, contiguous, updated in place.
        h: one or two destinations ``(tensor, offset, row_stride)`` (elements) for h, all
            float32 or all bfloat16.

    Returns:
        A function of no arguments that runs the update with torch's thread count.
    """
    module = _module()
    for t in (gates, c, *(d for d, _, _ in h)):
        if not t.is_contiguous() or t.device.type != "cpu":
            raise ValueError("lstm_cell: every buffer must be a contiguous CPU tensor")
    if c.dtype != torch.float32 or {d.dtype for d, _, _ in h} not in (
        {torch.float32},
        {torch.bfloat16},
    ):
        raise ValueError("lstm_cell: c is float32; the h destinations all float32 or bfloat16")
    if gates.numel() != rows * 4 * span or c.numel() != rows * span:
        raise ValueError(f"lstm_cell: gates/c do not hold {rows} rows of 4 x {span} / {span}")
    for d, off, row in h:
        if row < span or off + (rows - 1) * row + span > d.numel():
            raise ValueError(f"lstm_cell: {rows} rows of {span} at {off} + k {row} overrun h")
    (h0, off0, row0), second = h[0], (h[1] if len(h) > 1 else None)
    args = (
        gates.data_ptr(),
        int(gates.dtype == torch.bfloat16),
        rows,
        span,
        gates.numel() // rows,
        c.data_ptr(),
        c.numel() // rows,
        _address(h0, off0),
        row0,
        0 if second is None else _address(second[0], second[1]),
        0 if second is None else second[2],
        int(h0.dtype == torch.bfloat16),
    )
    return _bound(module.lstm_cell, args)


def fast_bf16_gemv() -> bool:
    """Whether one env's bfloat16 GEMM has its AVX512_BF16 loop here (else the library's
    GEMM is the faster one)."""
    return NATIVE is not None and bool(NATIVE.fast_bf16())


def gemv_bf16_call(w: torch.Tensor, z: torch.Tensor, out: torch.Tensor) -> Callable[[], None]:
    """A ready call of ``out = w @ z`` for one env: `w` `(M, R, K)`, `z` `(M, K, 1)`, `out`
    `(M, R, 1)`, bfloat16, contiguous CPU tensors that outlive it (`_native.c`)."""
    module = _module()
    m, r, k = w.shape
    for t, shape in ((w, (m, r, k)), (z, (m, k, 1)), (out, (m, r, 1))):
        if t.shape != shape or t.dtype != torch.bfloat16 or not t.is_contiguous():
            raise ValueError(
                f"gemv_bf16: need contiguous bfloat16 w (M, R, K), z (M, K, 1), out (M, R, 1); "
                f"got {tuple(w.shape)}, {tuple(z.shape)}, {tuple(out.shape)}"
            )
    return _bound(module.gemv_bf16, (w.data_ptr(), z.data_ptr(), out.data_ptr(), m, r, k))


def gemm_int8_call(
    q: torch.Tensor, scale: torch.Tensor, bias: torch.Tensor, z: torch.Tensor, out: torch.Tensor
) -> Callable[[], None]:
    """A ready call of ``out[m, n, r] = scale[m, r] * sum_k q[m, r, k] z[m, n, k] + bias[m, r]``:
    `q` `(M, R, K)` int8 with K a multiple of 32, `scale` and `bias` `(M, R)`, `z` `(M, N, K)`,
    `out` `(M, N, R)` float32, contiguous CPU tensors that outlive it (`_native.c`)."""
    module = _module()
    (m, r, k), n = q.shape, z.shape[1]
    expect: list[tuple[torch.Tensor, torch.dtype, tuple[int, ...]]] = [
        (q, torch.int8, (m, r, k)),
        (scale, torch.float32, (m, r)),
        (bias, torch.float32, (m, r)),
        (z, torch.float32, (m, n, k)),
        (out, torch.float32, (m, n, r)),
    ]
    for t, dtype, shape in expect:
        if t.shape != shape or t.dtype != dtype or not t.is_contiguous():
            raise ValueError(
                f"gemm_int8: need contiguous q (M, R, K) int8, scale and bias (M, R), z (M, N, K) "
                f"and out (M, N, R) float32; got a {t.dtype} {tuple(t.shape)} for {shape}"
            )
    ptrs = (q.data_ptr(), scale.data_ptr(), bias.data_ptr(), z.data_ptr(), out.data_ptr())
    return _bound(module.gemm_int8, (*ptrs, m, r, k, n))
