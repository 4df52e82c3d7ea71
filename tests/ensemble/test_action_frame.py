"""action_frame='joint_delta': members learn target - joint_pos, the estimator adds it back."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from safechem_core.datasets import Episode, read_robomimic  # noqa: E402
from safechem_core.ensemble import BcRnnEnsemble, train_ensemble  # noqa: E402
from safechem_core.ensemble.checkpoint import EnsembleCheckpoint, load_checkpoint  # noqa: E402
from safechem_core.ensemble.data import in_action_frame  # noqa: E402
from safechem_core.errors import DatasetError  # noqa: E402
from safechem_core.layout import JOINT_POS  # noqa: E402
from tests.ensemble.ensemble_helpers import random_checkpoint, tiny_train_config, write_synthetic  # noqa: E402


def _episode(seed: int, length: int = 7) -> Episode:
    rng = np.random.default_rng(seed)
    return Episode(name=f"demo_{seed}", obs=rng.normal(size=(length, 29)),
                   actions=rng.normal(size=(length, 8)))  # fmt: skip


def test_joint_delta_subtracts_the_observed_joint_positions_only() -> None:
    eps = [_episode(0), _episode(1)]
    before = [ep.actions.copy() for ep in eps]
    out = in_action_frame(eps, "joint_delta")
    for ep, orig, new in zip(eps, before, out):
        for t in range(ep.length):  # element by element, not the vectorised expression
            for j in range(7):
                assert new.actions[t, j] == pytest.approx(orig[t, j] - ep.obs[t, 9 + j])
            assert new.actions[t, 7] == orig[t, 7]  # gripper width stays absolute
        np.testing.assert_array_equal(ep.actions, orig)  # the input demos are not modified
        assert new.obs is ep.obs and new.name == ep.name
    assert [e.actions is o.actions for e, o in zip(in_action_frame(eps, "absolute"), eps)] == [
        True,
        True,
    ]


def test_joint_delta_needs_layout_observations() -> None:
    ep = Episode(name="demo_x", obs=np.zeros((3, 12)), actions=np.zeros((3, 8)))
    with pytest.raises(DatasetError, match="demo_x"):
        in_action_frame([ep], "joint_delta")


def test_estimator_adds_the_joint_positions_back_and_keeps_the_variance() -> None:
    ckpt, _ = random_checkpoint(n_members=3)
    delta_cfg = ckpt.config.model_copy(update={"action_frame": "joint_delta"})
    delta = EnsembleCheckpoint(config=delta_cfg, tensors=ckpt.tensors, meta=ckpt.meta)
    a = BcRnnEnsemble(ckpt, "h", device="cpu")
    b = BcRnnEnsemble(delta, "h", device="cpu")
    rng = np.random.default_rng(3)
    for _ in range(5):
        obs = rng.normal(size=(4, 29))
        oa, ob = a.predict(obs), b.predict(obs)
        assert oa.member_actions is not None and ob.member_actions is not None
        shift = ob.member_actions - oa.member_actions
        np.testing.assert_allclose(shift[:, :, :7], np.broadcast_to(obs[:, 9:16], (3, 4, 7)))
        np.testing.assert_allclose(shift[:, :, 7], 0.0)
        np.testing.assert_allclose(ob.action - oa.action, np.c_[obs[:, 9:16], np.zeros(4)])
        np.testing.assert_allclose(ob.sigma2, oa.sigma2, rtol=1e-9, atol=1e-12)


def test_training_in_joint_delta_normalises_the_delta_actions(tmp_path: Path) -> None:
    path, _ = write_synthetic(tmp_path / "d.hdf5", n_demos=12, length=10, n_valid=2)
    cfg = tiny_train_config(epochs=1, steps_per_epoch=2, action_frame="joint_delta")
    res = train_ensemble(path, cfg, tmp_path / "d.pt")
    ckpt, _ = load_checkpoint(res.checkpoint)
    assert ckpt.config.action_frame == "joint_delta"
    train = read_robomimic(path).split("train")
    delta = np.concatenate([e.actions[:, :7] - e.obs[:, JOINT_POS] for e in train])
    grip = np.concatenate([e.actions[:, 7] for e in train])
    np.testing.assert_allclose(ckpt.tensors["act_mean"].numpy()[:7], delta.mean(0), atol=1e-5)
    np.testing.assert_allclose(ckpt.tensors["act_std"].numpy()[:7], delta.std(0), rtol=1e-5)
    assert ckpt.tensors["act_mean"].numpy()[7] == pytest.approx(grip.mean(), abs=1e-5)
