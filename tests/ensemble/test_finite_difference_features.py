"""``rel_rot6d_fine_fdvel_v1``: the fine features with the joint velocities replaced by the
control step's finite difference of the joint positions, the same at training and run time."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from safechem_core.ensemble import BcRnnEnsemble, train_ensemble  # noqa: E402
from safechem_core.ensemble import estimator as estimator_mod  # noqa: E402
from safechem_core.ensemble.checkpoint import load_checkpoint  # noqa: E402
from safechem_core.ensemble.data import with_features  # noqa: E402
from safechem_core.ensemble.features import (  # noqa: E402
    feature_dim,
    features,
    needs_previous_joints,
    previous_joints,
    velocity_columns,
)
from tests.ensemble.ensemble_helpers import tiny_train_config, write_synthetic  # noqa: E402

FD = "rel_rot6d_fine_fdvel_v1"


def test_the_velocity_columns_are_the_joint_positions_finite_difference() -> None:
    obs = np.random.default_rng(0).normal(size=(6, 29))
    prev = previous_joints(obs)
    np.testing.assert_array_equal(prev[0], obs[0, 9:16])  # step 0: no step before
    np.testing.assert_array_equal(prev[1:], obs[:-1, 9:16])
    got, fine = features(FD, obs, prev), features("rel_rot6d_fine_v1", obs)
    assert got.shape == (6, 43) == (6, feature_dim(FD, 29))
    cols = velocity_columns(FD, 29)
    assert cols == slice(18, 25)
    np.testing.assert_allclose(got[:, cols], (obs[:, 9:16] - prev) / 0.02)
    np.testing.assert_array_equal(got[0, cols], np.zeros(7))
    np.testing.assert_array_equal(np.delete(got, np.s_[18:25], 1), np.delete(fine, np.s_[18:25], 1))
    assert needs_previous_joints(FD) and not needs_previous_joints("rel_rot6d_fine_v1")
    with pytest.raises(ValueError, match="previous step's joint positions"):
        features(FD, obs)


def test_run_time_features_are_the_training_features_step_by_step(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path, eps = write_synthetic(tmp_path / "d.hdf5", n_demos=8, length=10, n_valid=2)
    res = train_ensemble(path, tiny_train_config(features=FD), tmp_path / "d.pt")
    ckpt, _ = load_checkpoint(res.checkpoint)
    assert ckpt.config.features == FD and ckpt.shape.obs_dim == 43
    seen: list[np.ndarray] = []
    real = estimator_mod.features

    def spy(name: str, obs: np.ndarray, prev: np.ndarray | None = None) -> np.ndarray:
        out = real(name, obs, prev)
        seen.append(out)
        return out

    monkeypatch.setattr(estimator_mod, "features", spy)
    est = BcRnnEnsemble.load(res.checkpoint, device="cpu")
    a, b = eps[0], eps[1]
    est.reset(n_envs=2)
    for t in range(6):
        est.predict(np.stack([a.obs[t], b.obs[t]]))
    est.reset(mask=np.array([False, True]))  # env 1 starts a new episode: b again
    for t in range(6, 9):
        est.predict(np.stack([a.obs[t], b.obs[t - 6]]))
    train_a, train_b = (with_features([ep], FD)[0].obs for ep in (a, b))
    np.testing.assert_allclose(np.stack([s[0] for s in seen]), train_a[:9], rtol=0, atol=1e-12)
    got_b = np.stack([s[1] for s in seen])
    np.testing.assert_allclose(got_b[:6], train_b[:6], rtol=0, atol=1e-12)
    np.testing.assert_allclose(got_b[6:], train_b[:3], rtol=0, atol=1e-12)  # after the reset
