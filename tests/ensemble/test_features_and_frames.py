"""The feature transform, the joint_delta_vel frame and the cosine schedule (no simulator)."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from safechem_core.datasets import Episode  # noqa: E402
from safechem_core.ensemble import BcRnnEnsemble, train_config, train_ensemble  # noqa: E402
from safechem_core.ensemble.checkpoint import EnsembleCheckpoint, load_checkpoint  # noqa: E402
from safechem_core.ensemble.data import in_action_frame, velocity_gain  # noqa: E402
from safechem_core.ensemble.features import (  # noqa: E402
    feature_dim,
    features,
    rotation_6d,
    velocity_columns,
)
from safechem_core.ensemble.strategies import lr_factor  # noqa: E402
from safechem_core.errors import ConfigError  # noqa: E402
from safechem_core.robot.rotations import matrix_from_quat  # noqa: E402
from tests.ensemble.ensemble_helpers import random_checkpoint, tiny_train_config, write_synthetic  # noqa: E402


def _unit_quats(n: int, seed: int = 0) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_rotation_6d_is_the_matrix_first_two_columns_and_sign_free() -> None:
    quats = _unit_quats(20)
    got = rotation_6d(quats)
    for q, r6 in zip(quats, got):
        r = np.asarray(matrix_from_quat(q))  # the SDK's own rotation code as the reference
        np.testing.assert_allclose(r6, np.r_[r[:, 0], r[:, 1]], atol=1e-12)
    np.testing.assert_allclose(rotation_6d(-quats), got, atol=1e-12)  # q and -q: one rotation


def test_rel_features_layout() -> None:
    obs = np.random.default_rng(1).normal(size=(5, 29))
    f = features("rel_rot6d_v1", obs)
    assert f.shape == (5, 37) == (5, feature_dim("rel_rot6d_v1", 29))
    np.testing.assert_array_equal(f[:, 0:3], obs[:, 0:3])
    np.testing.assert_allclose(f[:, 3:9], rotation_6d(obs[:, 3:7]))
    np.testing.assert_array_equal(f[:, 9:31], obs[:, 7:29])  # gripper .. goal, in order
    np.testing.assert_allclose(f[:, 31:34], obs[:, 23:26] - obs[:, 0:3])
    np.testing.assert_allclose(f[:, 34:37], obs[:, 26:29] - obs[:, 23:26])
    assert features("raw", obs) is not None and features("raw", obs).shape == (5, 29)
    with pytest.raises(ConfigError, match="29-D"):
        features("rel_rot6d_v1", obs[:, :12])


def test_fine_features_resolve_millimetres_near_the_goal() -> None:
    obs = np.random.default_rng(2).normal(size=(5, 29)) * 0.05
    f = features("rel_rot6d_fine_v1", obs)
    assert f.shape == (5, 43) == (5, feature_dim("rel_rot6d_fine_v1", 29))
    np.testing.assert_array_equal(f[:, :37], features("rel_rot6d_v1", obs))
    np.testing.assert_allclose(f[:, 37:40], np.tanh((obs[:, 23:26] - obs[:, 0:3]) / 0.01))
    np.testing.assert_allclose(f[:, 40:43], np.tanh((obs[:, 26:29] - obs[:, 23:26]) / 0.01))
    near, far = np.zeros((2, 29)), np.zeros((2, 29))
    near[1, 26], far[0, 26], far[1, 26] = 0.002, 0.30, 0.302  # the goal 2 mm apart in x
    d_near = np.diff(features("rel_rot6d_fine_v1", near)[:, 40])[0]
    d_far = np.diff(features("rel_rot6d_fine_v1", far)[:, 40])[0]
    assert d_near > 0.19 and abs(d_far) < 1e-6  # steep at the goal, flat far from it


def test_fine_novel_features_are_fine_without_the_velocities() -> None:
    obs = np.random.default_rng(3).normal(size=(5, 29)) * 0.05
    f = features("rel_rot6d_fine_novel_v1", obs)
    assert f.shape == (5, 36) == (5, feature_dim("rel_rot6d_fine_novel_v1", 29))
    fine = features("rel_rot6d_fine_v1", obs)
    np.testing.assert_array_equal(f, np.delete(fine, np.s_[18:25], axis=1))
    np.testing.assert_array_equal(f[:, :30], features("rel_rot6d_novel_v1", obs))
    moved = obs.copy()
    moved[:, 16:23] += 1.0  # the joint velocities change nothing
    np.testing.assert_array_equal(features("rel_rot6d_fine_novel_v1", moved), f)
    assert velocity_columns("rel_rot6d_fine_novel_v1", 29) is None
    assert velocity_columns("rel_rot6d_fine_v1", 29) == slice(18, 25)


def _lagging_episode(seed: int, gain: np.ndarray, length: int = 30) -> Episode:
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(length, 29))
    act = rng.normal(size=(length, 8)) * 0.01
    act[:, :7] += obs[:, 9:16] + gain * obs[:, 16:23]
    return Episode(name=f"demo_{seed}", obs=obs, actions=act)


def test_velocity_gain_recovers_the_lag_and_the_frame_removes_it() -> None:
    gain = np.linspace(0.08, 0.14, 7)
    eps = [_lagging_episode(s, gain) for s in range(6)]
    fitted = velocity_gain(eps)
    np.testing.assert_allclose(fitted, gain, atol=0.005)
    out = in_action_frame(eps, "joint_delta_vel", fitted)
    for ep, new in zip(eps, out):
        for t in (0, 7, 29):  # element by element against the definition
            for j in range(7):
                want = ep.actions[t, j] - ep.obs[t, 9 + j] - fitted[j] * ep.obs[t, 16 + j]
                assert new.actions[t, j] == pytest.approx(want)
            assert new.actions[t, 7] == ep.actions[t, 7]


def test_estimator_adds_position_and_velocity_term_back() -> None:
    ckpt, _ = random_checkpoint(n_members=3)
    gain = np.linspace(0.1, 0.13, 7)
    cfg = ckpt.config.model_copy(update={"action_frame": "joint_delta_vel"})
    tensors = dict(ckpt.tensors, act_vel_gain=torch.as_tensor(gain, dtype=torch.float32))
    vel = EnsembleCheckpoint(config=cfg, tensors=tensors, meta=ckpt.meta)
    a, b = BcRnnEnsemble(ckpt, "h", device="cpu"), BcRnnEnsemble(vel, "h", device="cpu")
    obs = np.random.default_rng(2).normal(size=(4, 29))
    oa, ob = a.predict(obs), b.predict(obs)
    ref = obs[:, 9:16] + gain.astype(np.float32) * obs[:, 16:23]
    np.testing.assert_allclose(ob.action[:, :7] - oa.action[:, :7], ref, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(ob.sigma2, oa.sigma2, rtol=1e-9, atol=1e-12)


def test_training_with_features_and_velocity_frame_round_trips(tmp_path: Path) -> None:
    path, eps = write_synthetic(tmp_path / "d.hdf5", n_demos=12, length=10, n_valid=2)
    cfg = tiny_train_config(
        action_frame="joint_delta_vel",
        features="rel_rot6d_v1",
        lr_schedule="cosine",
        lr_warmup_steps=1,
        max_grad_norm=1.0,
    )
    res = train_ensemble(path, cfg, tmp_path / "d.pt")
    ckpt, _ = load_checkpoint(res.checkpoint)
    assert ckpt.config.features == "rel_rot6d_v1" and ckpt.shape.obs_dim == 37
    assert ckpt.meta["raw_obs_dim"] == 29 and ckpt.tensors["act_vel_gain"].shape == (7,)
    np.testing.assert_allclose(
        ckpt.tensors["act_vel_gain"].numpy(), velocity_gain(eps[:10]), rtol=1e-5
    )
    est = BcRnnEnsemble.load(res.checkpoint, device="cpu")
    out = est.predict(eps[0].obs[:3])  # the 29-D observation in, the features inside
    assert out.action.shape == (3, 8) and np.all(np.isfinite(out.action))
    with pytest.raises(ValueError, match="expected"):
        est.predict(np.zeros((3, 37)))


def test_cosine_schedule_warms_up_and_decays_to_the_floor() -> None:
    cfg = train_config("quick", lr_schedule="cosine", lr_warmup_steps=10, lr_final_fraction=0.1)
    total = 110
    f = [lr_factor(s, total, cfg) for s in range(total)]
    assert f[0] == pytest.approx(0.1) and f[9] == pytest.approx(1.0)
    assert f[-1] == pytest.approx(0.1) and all(a >= b for a, b in itertools.pairwise(f[9:]))
    flat = train_config("quick", lr_schedule="constant")
    assert {lr_factor(s, total, flat) for s in range(total)} == {1.0}


def test_vel_input_scale_multiplies_each_sequences_velocities_by_one_factor() -> None:
    from safechem_core.ensemble.strategies import _train_batch
    from safechem_core.ensemble.train import _prepare

    eps = [_lagging_episode(s, np.full(7, 0.1), length=12) for s in range(4)]
    for ep in eps:
        ep.obs[:, 16:23] += 2.0  # velocities off zero, so the normaliser's mean matters
    cfg = tiny_train_config(features="rel_rot6d_v1", vel_input_scale=0.2, seq_length=6)
    job, norm, _, _ = _prepare(eps, [], cfg, "cpu")
    windows = np.arange(job.train.n_windows)
    clean = job.train.gather(windows, cfg.seq_length)[0]
    torch.manual_seed(0)
    obs, act, _ = (t.numpy() for t in _train_batch(job.train, windows, job))
    cols = slice(18, 25)
    raw_clean = clean[..., cols] * norm.obs_std[cols] + norm.obs_mean[cols]
    raw_got = obs[..., cols] * norm.obs_std[cols] + norm.obs_mean[cols]
    ratio = raw_got / raw_clean
    per_seq = ratio.reshape(len(windows), -1)
    np.testing.assert_allclose(per_seq, np.broadcast_to(per_seq[:, :1], per_seq.shape), rtol=1e-4)
    assert np.all((per_seq > np.exp(-0.2) - 1e-5) & (per_seq < np.exp(0.2) + 1e-5))
    assert np.ptp(per_seq[:, 0]) > 0.05  # the factors differ between sequences
    np.testing.assert_array_equal(np.delete(obs, np.s_[18:25], axis=-1),
                                  np.delete(clean, np.s_[18:25], axis=-1))  # fmt: skip
    np.testing.assert_array_equal(act, job.train.gather(windows, cfg.seq_length)[1])
    with pytest.raises(ValueError, match="vel_input_scale"):
        tiny_train_config(vel_input_scale=1.5)


def test_an_unknown_feature_set_is_refused_by_name() -> None:
    with pytest.raises(ValueError, match="features"):
        tiny_train_config(features="rel_rot6d_fine_novel_v9")
    with pytest.raises(ConfigError, match="'rel_rot6d_fine_novel_v9' is not a known"):
        features("rel_rot6d_fine_novel_v9", np.zeros((2, 29)))
