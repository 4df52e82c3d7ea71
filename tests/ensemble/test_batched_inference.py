"""The batched estimator equals each member run as its own `nn.LSTM` model (+ head) to 1e-5."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

torch = pytest.importorskip("torch")

from safechem_core.ensemble.checkpoint import EnsembleCheckpoint  # noqa: E402
from safechem_core.ensemble.estimator import BcRnnEnsemble  # noqa: E402
from safechem_core.errors import ConfigError  # noqa: E402
from tests.ensemble.ensemble_helpers import random_checkpoint  # noqa: E402


def reference_actions(
    members: list, tensors: dict, obs_seq: np.ndarray, resets: np.ndarray, mode: str, k: int
) -> np.ndarray:
    """`(T, M, N, 8)` per-member actions, each member an nn.LSTM run env by env, segment by
    segment (a fresh zero state at every reset), GMM decoded straight from the definition."""
    steps, n_envs, _ = obs_seq.shape
    obs_mean, obs_std = tensors["obs_mean"].double(), tensors["obs_std"].double()
    act_mean, act_std = tensors["act_mean"].double(), tensors["act_std"].double()
    out = np.zeros((steps, len(members), n_envs, 8))
    for m, net in enumerate(members):
        for e in range(n_envs):
            starts = [t for t in range(steps) if resets[t, e]] + [steps]
            for s0, s1 in itertools.pairwise(starts):
                x = (torch.as_tensor(obs_seq[s0:s1, e]) - obs_mean) / obs_std
                with torch.no_grad():
                    raw, _ = net(x.float()[None])  # (1, L, out), zero initial state
                raw = raw[0].double()
                means = raw[:, : k * 8].reshape(-1, k, 8)
                logits = raw[:, 2 * k * 8 :]
                if mode == "best_mode":
                    best = logits.argmax(dim=-1)
                    a = means[torch.arange(means.shape[0]), best]
                else:
                    a = (torch.softmax(logits, -1)[..., None] * means).sum(dim=1)
                out[s0:s1, m, e] = (a * act_std + act_mean).numpy()
    return out


@pytest.mark.parametrize("mode", ["best_mode", "mixture_mean"])
@pytest.mark.parametrize("layers", [1, 2])
def test_batched_equals_per_member_lstm_with_resets(mode: str, layers: int) -> None:
    modes = 3
    ckpt, members = random_checkpoint(n_members=4, hidden=24, layers=layers, modes=modes)
    est = BcRnnEnsemble(ckpt, "h", device="cpu", action_mode=mode, hidden_reset="never")
    rng = np.random.default_rng(1)
    steps, n_envs = 14, 5
    obs_seq = np.cumsum(rng.normal(size=(steps, n_envs, 29)), axis=0)
    resets = np.zeros((steps, n_envs), dtype=bool)
    resets[0] = True
    resets[3, 1] = resets[7, 1] = resets[5, 2] = resets[11, 4] = resets[12, 0] = True
    est.reset(n_envs=n_envs)
    got = []
    for t in range(steps):
        if t > 0 and resets[t].any():
            est.reset(mask=resets[t])
        got.append(est.predict(obs_seq[t]))
    ref = reference_actions(members, ckpt.tensors, obs_seq, resets, mode, modes)
    member_actions = np.stack([o.member_actions for o in got])
    np.testing.assert_allclose(member_actions, ref, atol=1e-5, rtol=0)
    for t, o in enumerate(got):
        np.testing.assert_allclose(o.action, ref[t].mean(axis=0), atol=1e-5)
        np.testing.assert_allclose(o.sigma2, np.var(ref[t], axis=0), atol=1e-5)


def test_hidden_reset_every_horizon_matches_segmented_reference() -> None:
    ckpt, members = random_checkpoint(n_members=3, hidden=16)
    est = BcRnnEnsemble(ckpt, "h", device="cpu", hidden_reset=4)
    rng = np.random.default_rng(2)
    steps, n_envs = 11, 3
    obs_seq = rng.normal(size=(steps, n_envs, 29))
    est.reset(n_envs=n_envs)
    est.predict(obs_seq[0])
    est.predict(obs_seq[1])
    est.reset(mask=np.array([False, True, False]))  # env 1's horizon restarts at step 2
    got = [est.predict(obs_seq[t]) for t in range(2, steps)]
    resets = np.zeros((steps, n_envs), dtype=bool)
    resets[[0, 4, 8], :] = True
    resets[:, 1] = False
    resets[[0, 2, 6, 10], 1] = True
    ref = reference_actions(members, ckpt.tensors, obs_seq, resets, "best_mode", 3)
    np.testing.assert_allclose(np.stack([o.member_actions for o in got]), ref[2:], atol=1e-5)


def test_first_k_members_are_the_first_k() -> None:
    ckpt, _ = random_checkpoint(n_members=5)
    full = BcRnnEnsemble(ckpt, "abc", device="cpu")
    part = BcRnnEnsemble(ckpt, "abc", device="cpu", members=2)
    obs = np.random.default_rng(3).normal(size=(4, 29))
    full.reset(4)
    part.reset(4)
    a, b = full.predict(obs), part.predict(obs)
    assert part.n_members == 2 and b.member_actions.shape == (2, 4, 8)
    np.testing.assert_array_equal(b.member_actions, a.member_actions[:2])
    assert full.estimator_key == "abc" and part.estimator_key == "abc+members=2"
    never = BcRnnEnsemble(ckpt, "abc", device="cpu", members=2, hidden_reset="never")
    assert never.estimator_key == "abc+members=2+hidden_reset=never"


@pytest.mark.parametrize("precision", ["bfloat16", "int8"])
@pytest.mark.parametrize(("layers", "hidden"), [(2, 32), (1, 20), (3, 20)])
def test_reduced_precisions_track_float32_and_are_bound_to_their_thresholds(
    precision: str, layers: int, hidden: int
) -> None:
    # mixture_mean: a continuous function of the weights (best_mode may flip a near-tied mode);
    # 1 and 3 layers and a hidden size off the 16-row padding: every row range of the state
    # buffers (input, "1" row, each layer's h) is read and written where it belongs
    ckpt, _ = random_checkpoint(n_members=4, hidden=hidden, layers=layers)
    f32 = BcRnnEnsemble(ckpt, "abc", device="cpu", action_mode="mixture_mean")
    low = BcRnnEnsemble(
        ckpt,
        "abc",
        device="cpu",
        action_mode="mixture_mean",
        precision=precision,  # type: ignore[arg-type]
    )
    assert f32._stack.w[0].dtype == torch.float32
    weights = low._stack.q if precision == "int8" else low._stack.w  # type: ignore[attr-defined]
    assert weights[0].dtype == getattr(torch, precision)
    assert low.estimator_key == f"abc+mixture_mean+{precision}"
    rng = np.random.default_rng(4)
    f32.reset(3)
    low.reset(3)
    diffs, scales = [], []
    for t in range(20):
        if t == 9:
            mask = np.array([False, True, False])
            f32.reset(mask=mask)
            low.reset(mask=mask)
        obs = rng.normal(size=(3, 29))
        a, b = f32.predict(obs), low.predict(obs)
        diffs.append(np.abs(a.member_actions - b.member_actions).max())
        scales.append(np.abs(a.member_actions).max())
        assert b.member_actions.dtype == np.float64 and np.isfinite(b.sigma2).all()
    # bfloat16 keeps 8 mantissa bits (relative 2^-9 per weight), int8 a 255-step grid per
    # gate row: both measured well under 1 % of the scale
    assert 0.0 < max(diffs) < 0.03 * max(scales)
    with pytest.raises(ConfigError, match="'precision' = 'half'"):
        BcRnnEnsemble(ckpt, "abc", device="cpu", precision="half")  # type: ignore[arg-type]


def test_outputs_are_float64_finite_and_far_inputs_stay_finite() -> None:
    ckpt, _ = random_checkpoint()
    est = BcRnnEnsemble(ckpt, "h", device="cpu")
    est.reset(2)
    out = est.predict(np.full((2, 29), 1e6))
    assert out.action.dtype == np.float64 and np.isfinite(out.member_actions).all()


def test_bad_inputs_are_clear_errors() -> None:
    ckpt, _ = random_checkpoint()
    est = BcRnnEnsemble(ckpt, "h", device="cpu")
    est.reset(2)
    with pytest.raises(ValueError, match=r"expected \(n_envs, 29\)"):
        est.predict(np.zeros((2, 28)))
    bad = np.zeros((2, 29))
    bad[1, 4] = np.nan
    with pytest.raises(ValueError, match=r"obs\[1, 4\]"):
        est.predict(bad)
    with pytest.raises(ValueError, match="reset for 2"):
        est.predict(np.zeros((3, 29)))
    with pytest.raises(ValueError, match="mask has shape"):
        est.reset(mask=np.ones(3, dtype=bool))


@settings(max_examples=8, deadline=None)
@given(perm_seed=st.integers(0, 10_000), n_envs=st.integers(1, 4))
def test_invariant_to_member_order(perm_seed: int, n_envs: int) -> None:
    ckpt, _ = random_checkpoint(n_members=4, hidden=8, layers=1, modes=2)
    perm = np.random.default_rng(perm_seed).permutation(4)
    shuffled = dict(ckpt.tensors)
    for name in ("w0", "b0", "head_w", "head_b"):
        shuffled[name] = ckpt.tensors[name][torch.as_tensor(perm)]
    other = EnsembleCheckpoint(ckpt.config, shuffled, ckpt.meta)
    a = BcRnnEnsemble(ckpt, "a", device="cpu")
    b = BcRnnEnsemble(other, "b", device="cpu")
    obs = np.random.default_rng(perm_seed).normal(size=(3, n_envs, 29))
    a.reset(n_envs)
    b.reset(n_envs)
    for o in obs:
        x, y = a.predict(o), b.predict(o)
    # float32 GEMMs may round differently by a member's position in the batch (the library
    # GEMM without AVX-512 differs by ~3e-8): equal to float32 precision, not bit for bit
    np.testing.assert_allclose(y.member_actions, x.member_actions[perm], rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(y.action, x.action, atol=1e-7)
    np.testing.assert_allclose(y.sigma2, x.sigma2, rtol=1e-4, atol=1e-10)
