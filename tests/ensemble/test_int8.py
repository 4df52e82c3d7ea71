"""The int8 precision: its quantisation, and its compiled kernels against the torch path."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from safechem_core.ensemble import int8, native  # noqa: E402
from safechem_core.ensemble.estimator import BcRnnEnsemble  # noqa: E402
from tests.ensemble.ensemble_helpers import has_loop, random_checkpoint  # noqa: E402


def test_quantise_rows_is_within_half_a_step_of_each_weight() -> None:
    w = torch.randn(3, 5, 64)
    w[1, 2] = 0.0  # an all-zero row keeps a unit scale and zero codes
    w[2, 0, 7] = -40.0  # an outlier sets its own row's step only
    q, s = int8.quantise_rows(w)
    assert q.dtype == torch.int8 and s.shape == (3, 5) and int(q.abs().max()) == 127
    assert torch.all((w - s.unsqueeze(-1) * q.float()).abs() <= s.unsqueeze(-1) / 2 + 1e-7)
    assert float(s[1, 2]) == 1.0 and not q[1, 2].any()
    assert float(s[2, 0]) == pytest.approx(40.0 / 127) and float(s[2, 1]) < 0.1


def _rollout(est: BcRnnEnsemble, n_envs: int, steps: int = 12) -> np.ndarray:
    """Member actions over a rollout with per-env resets at different steps; env e sees the
    same observations whatever `n_envs` is."""
    obs = np.random.default_rng(7).normal(size=(steps, 64, 29))[:, :n_envs]
    est.reset(n_envs)
    out = []
    for t in range(steps):
        if t in (4, 9):
            est.reset(mask=np.arange(n_envs) % 2 == t % 2)
        out.append(est.predict(obs[t]).member_actions)
    return np.stack(out)


@pytest.mark.parametrize("loop", ["avx512", "generic"])
@pytest.mark.parametrize(("layers", "hidden", "n_envs"), [(2, 32, 1), (1, 20, 3), (3, 20, 6)])
def test_compiled_kernels_equal_the_torch_path(
    compiled, monkeypatch: pytest.MonkeyPatch, loop: str, layers: int, hidden: int, n_envs: int
) -> None:
    # 1..3 layers, a hidden size whose rows are padded, 1 env (the two-row loop) and 3 or 6
    # (envs four at a time and a remainder), resets of some envs mid-rollout
    if not has_loop(compiled, loop):
        pytest.skip(f"this CPU has no {loop} loop")
    compiled.select(loop)
    ckpt, _ = random_checkpoint(n_members=3, hidden=hidden, layers=layers)
    fast = BcRnnEnsemble(ckpt, "h", device="cpu", precision="int8", hidden_reset="never")
    got = _rollout(fast, n_envs)
    assert fast._stack._native  # type: ignore[attr-defined]
    monkeypatch.setattr(native, "NATIVE", None)
    plain = BcRnnEnsemble(ckpt, "h", device="cpu", precision="int8", hidden_reset="never")
    ref = _rollout(plain, n_envs)
    assert not plain._stack._native  # type: ignore[attr-defined]
    np.testing.assert_allclose(got, ref, atol=1e-5, rtol=0)


def test_many_envs_take_the_float32_gemm_with_the_same_numbers(compiled) -> None:
    ckpt, _ = random_checkpoint(n_members=2, hidden=16)
    n = int8.NATIVE_MAX_ENVS + 1
    est = BcRnnEnsemble(ckpt, "h", device="cpu", precision="int8", hidden_reset="never")
    wide = _rollout(est, n, steps=6)
    assert not est._stack._native  # type: ignore[attr-defined]
    narrow = _rollout(est, 1, steps=6)  # env 0 alone: the compiled kernel
    assert est._stack._native  # type: ignore[attr-defined]
    np.testing.assert_allclose(wide[:, :, :1], narrow, atol=1e-5, rtol=0)
