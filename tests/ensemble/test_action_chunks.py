"""Action chunks: chunk labels, and the estimator's temporal ensembling (no simulator)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from safechem_core.ensemble import BcRnnEnsemble, train_ensemble  # noqa: E402
from safechem_core.ensemble.data import chunk_labels, in_action_frame  # noqa: E402
from tests.ensemble.ensemble_helpers import (  # noqa: E402
    random_checkpoint,
    smooth_policy,
    synthetic_episodes,
    tiny_train_config,
    write_synthetic,
)


def test_chunk_labels_against_their_definition() -> None:
    rng = np.random.default_rng(0)
    acts, ref = rng.normal(size=(6, 8)), rng.normal(size=(6, 7))
    lab = chunk_labels(acts, ref, 3).reshape(6, 3, 8)
    for t in range(6):
        for j in range(3):
            src = acts[min(t + j, 5)]  # past the end the last action repeats
            np.testing.assert_allclose(lab[t, j, :7], src[:7] - ref[t])  # this step's reference
            assert lab[t, j, 7] == src[7]  # the gripper stays absolute
    one = chunk_labels(acts, ref, 1)
    np.testing.assert_allclose(one[:, :7], acts[:, :7] - ref)


def test_chunk_length_one_is_the_plain_frame() -> None:
    eps = synthetic_episodes(2, 5, 0, smooth_policy(0))
    for a, b in zip(
        in_action_frame(eps, "joint_delta"), in_action_frame(eps, "joint_delta", None, 1)
    ):
        np.testing.assert_array_equal(a.actions, b.actions)
    chunked = in_action_frame(eps, "joint_delta", None, 4)
    assert chunked[0].actions.shape == (5, 32)


def _chunked_estimator(k: int, decay: float) -> BcRnnEnsemble:
    ckpt, _ = random_checkpoint(n_members=2, action_dim=8 * k)
    return BcRnnEnsemble(ckpt, "h", device="cpu", chunk_decay=decay)


def test_temporal_ensemble_is_the_weighted_mean_of_pending_predictions() -> None:
    k, decay, n = 4, 0.3, 3
    est = _chunked_estimator(k, decay)
    assert est.action_dim == 8 and est.chunk_length == k
    est.reset(n_envs=n)
    rng = np.random.default_rng(1)
    chunks = [rng.normal(size=(2, n, k, 8)) for _ in range(7)]
    for t, c in enumerate(chunks):
        got = est._temporal_ensemble(c)
        # plain loop: every chunk made a = 0 .. k-1 steps ago holds a prediction for step t
        num, den = np.zeros((2, n, 8)), 0.0
        for a in range(min(k, t + 1)):
            w = np.exp(decay * a)  # older predictions weigh more (ACT)
            num += w * chunks[t - a][:, :, a]
            den += w
        np.testing.assert_allclose(got, num / den, rtol=1e-12)


def test_reset_mask_drops_an_envs_pending_predictions() -> None:
    est = _chunked_estimator(3, 0.01)
    rng = np.random.default_rng(2)
    obs = rng.normal(size=(2, 29))
    est.predict(obs)
    est.predict(obs)
    est.reset(mask=np.array([True, False]))
    after = est.predict(obs)
    fresh = _chunked_estimator(3, 0.01).predict(obs)  # same weights, a first step
    np.testing.assert_allclose(after.action[0], fresh.action[0], rtol=1e-6, atol=1e-9)
    assert not np.allclose(after.action[1], fresh.action[1])
    assert after.sigma2.shape == (2, 8) and after.member_actions.shape == (2, 2, 8)


@pytest.mark.slow
def test_trained_chunks_round_trip_and_bind_the_decay(tmp_path: Path) -> None:
    path, eps = write_synthetic(tmp_path / "d.hdf5", n_demos=10, length=8, n_valid=2)
    cfg = tiny_train_config(action_frame="joint_delta", chunk_length=4)
    res = train_ensemble(path, cfg, tmp_path / "d.pt")
    a = BcRnnEnsemble.load(res.checkpoint, device="cpu")
    b = BcRnnEnsemble.load(res.checkpoint, device="cpu", chunk_decay=0.5)
    assert a.shape.action_dim == 32 and a.action_dim == 8
    assert a.identity.differences(b.identity) == ["chunk_decay: 0.01 vs 0.5"]
    out = a.predict(eps[0].obs[:3])
    assert out.action.shape == (3, 8) and np.all(np.isfinite(out.action))
