"""The compiled kernels (`_native.c`) against the torch formulas they replace."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from safechem_core.ensemble import native  # noqa: E402
from safechem_core.ensemble.estimator import BcRnnEnsemble  # noqa: E402
from tests.ensemble.ensemble_helpers import has_loop, random_checkpoint  # noqa: E402

LOOPS = ["avx512", "generic"]


def _use(module, loop: str) -> None:  # type: ignore[no-untyped-def]
    if not has_loop(module, loop):
        pytest.skip(f"this CPU has no {loop} loop")
    module.select(loop)


def _reference(gates: torch.Tensor, c: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The LSTM update in float64 from rows of [i | f | o | g] segments."""
    i, f, o, g = gates.double().chunk(4, dim=1)
    c_new = torch.sigmoid(f) * c.double() + torch.sigmoid(i) * torch.tanh(g)
    return c_new, torch.sigmoid(o) * torch.tanh(c_new)


@pytest.mark.parametrize("loop", LOOPS)
@pytest.mark.parametrize("span", [1, 37, 1100])  # < 16, a masked tail, > one 1024 chunk
def test_lstm_cell_float32_matches_the_formula(compiled, loop: str, span: int) -> None:
    _use(compiled, loop)
    rows = 5
    gen = torch.Generator().manual_seed(span)
    gates = 4 * torch.randn(rows, 4 * span, generator=gen)
    gates[0, :4] = torch.tensor([60.0, -60.0, 0.0, -90.0])  # saturated gates stay finite
    c = torch.randn(rows, span, generator=gen)
    c_ref, h_ref = _reference(gates, c)
    h = torch.full((rows, span + 3), 7.0)  # a destination with a wider row: its stride
    h2 = torch.zeros(rows * span)
    native.lstm_cell_call(gates, rows, span, c, [(h, 1, span + 3), (h2, 0, span)])()
    np.testing.assert_allclose(c.double(), c_ref, atol=2e-6, rtol=0)
    np.testing.assert_allclose(h[:, 1 : span + 1].double(), h_ref, atol=2e-6, rtol=0)
    np.testing.assert_allclose(h2.view(rows, span).double(), h_ref, atol=2e-6, rtol=0)
    assert torch.all(h[:, 0] == 7.0) and torch.all(h[:, span + 1 :] == 7.0)  # nothing else


@pytest.mark.parametrize("loop", LOOPS)
def test_lstm_cell_bfloat16_rounds_to_nearest_even(compiled, loop: str) -> None:
    _use(compiled, loop)
    rows, span = 3, 200
    gen = torch.Generator().manual_seed(1)
    gates = (3 * torch.randn(rows, 4 * span, generator=gen)).bfloat16()
    c = torch.randn(rows, span, generator=gen)
    c_ref, h_ref = _reference(gates.float(), c)
    h = torch.zeros(rows, span, dtype=torch.bfloat16)
    native.lstm_cell_call(gates, rows, span, c, [(h, 0, span)])()
    np.testing.assert_allclose(c.double(), c_ref, atol=2e-6, rtol=0)
    expected = h_ref.float().bfloat16()  # torch's float32 -> bfloat16 is round-to-nearest-even
    same = (h == expected).float().mean().item()
    assert same > 0.99  # the rest lie within 1e-6 of a rounding boundary: one step apart
    step = expected.float().abs() * 2.0**-7 + 1e-30
    assert torch.all((h.float() - expected.float()).abs() <= step)


@pytest.mark.parametrize("loop", LOOPS)
@pytest.mark.parametrize("k", [432, 816, 45])  # the layers' K, and a tail of 13 past 32
def test_gemv_bf16_rounds_the_float32_sum_as_the_library_gemm(compiled, loop: str, k: int) -> None:
    _use(compiled, loop)
    m, r = 3, 70  # an odd row count: the two-row loop's last row alone
    gen = torch.Generator().manual_seed(k)
    w = torch.randn(m, r, k, generator=gen).bfloat16()
    z = torch.randn(m, k, 1, generator=gen).bfloat16()
    out = torch.full((m, r, 1), 9.0, dtype=torch.bfloat16)
    native.gemv_bf16_call(w, z, out)()
    exact = torch.bmm(w.double(), z.double()).float().bfloat16()  # the sum, rounded once
    library = torch.bmm(w, z)
    step = exact.float().abs() * 2.0**-7 + 1e-30  # one bfloat16 step
    for got in (out, library):  # both round a float32 sum; they differ by at most one step
        assert (got == exact).float().mean().item() > 0.97
        assert torch.all((got.float() - exact.float()).abs() <= step)
    with pytest.raises(ValueError, match="contiguous bfloat16"):
        native.gemv_bf16_call(w, z.float(), out)


@pytest.mark.skipif(not hasattr(os, "fork"), reason="no fork() on this platform")
def test_a_forked_child_runs_the_kernels_after_its_parent_did(compiled) -> None:
    # libgomp's threads do not survive fork(): without the atfork guard the child hangs
    w = torch.randn(4, 256, 96).bfloat16()
    z = torch.randn(4, 96, 1).bfloat16()
    out, again = (torch.zeros(4, 256, 1, dtype=torch.bfloat16) for _ in range(2))
    args = (w.data_ptr(), z.data_ptr(), out.data_ptr(), 4, 256, 96, 2)
    compiled.gemv_bf16(*args)  # the parent's thread team exists now
    pid = os.fork()
    if pid == 0:  # the child: only the compiled kernels, no torch op, then leave at once
        compiled.gemv_bf16(w.data_ptr(), z.data_ptr(), again.data_ptr(), 4, 256, 96, 2)
        same = np.array_equal(again.view(torch.int16).numpy(), out.view(torch.int16).numpy())
        os._exit(0 if same else 1)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0
            return
        time.sleep(0.05)
    os.kill(pid, 9)
    os.waitpid(pid, 0)
    pytest.fail("the forked child hung in the compiled kernels")


def test_layouts_that_would_overrun_are_refused(compiled) -> None:
    gates, c = torch.zeros(2, 40), torch.zeros(2, 10)
    with pytest.raises(ValueError, match="overrun h"):
        native.lstm_cell_call(gates, 2, 10, c, [(torch.zeros(19), 0, 10)])
    with pytest.raises(ValueError, match="all float32 or bfloat16"):
        native.lstm_cell_call(gates, 2, 10, c, [(torch.zeros(20, dtype=torch.float64), 0, 10)])
    with pytest.raises(ValueError, match="contiguous"):
        native.lstm_cell_call(gates, 2, 10, torch.zeros(10, 2).t(), [(torch.zeros(20), 0, 10)])
    with pytest.raises(ValueError, match="K must be a positive multiple of 32"):
        compiled.gemm_int8(0, 0, 0, 0, 0, 1, 4, 40, 1, 1)
    with pytest.raises(ValueError, match="'avx1024' is not available"):
        compiled.select("avx1024")


@pytest.mark.parametrize(("layers", "n_envs"), [(2, 1), (3, 5)])
def test_bfloat16_step_with_the_fused_update_tracks_the_torch_ops(
    compiled, monkeypatch: pytest.MonkeyPatch, layers: int, n_envs: int
) -> None:
    # the two differ only where an h lands within ~1e-7 of a bfloat16 rounding boundary
    ckpt, _ = random_checkpoint(n_members=3, hidden=24, layers=layers)
    kw = {"device": "cpu", "precision": "bfloat16", "action_mode": "mixture_mean"}
    fused = BcRnnEnsemble(ckpt, "h", **kw)  # type: ignore[arg-type]
    fused.reset(n_envs)  # the buffers, and the fused calls over them, are made at reset
    monkeypatch.setattr(native, "NATIVE", None)
    plain = BcRnnEnsemble(ckpt, "h", **kw)  # type: ignore[arg-type]
    plain.reset(n_envs)
    assert fused._stack._cells and not plain._stack._cells  # type: ignore[attr-defined]
    rng = np.random.default_rng(3)
    for t in range(12):
        if t == 6:
            mask = np.arange(n_envs) == 0
            fused.reset(mask=mask)
            plain.reset(mask=mask)
        obs = rng.normal(size=(n_envs, 29))
        a, b = fused.predict(obs).member_actions, plain.predict(obs).member_actions
        assert np.abs(a - b).max() <= 0.01 * np.abs(b).max()
