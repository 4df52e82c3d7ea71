"""The command_delta action frame: labels, features and the estimator's command state."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from safechem_core.datasets import Episode  # noqa: E402
from safechem_core.demos import STATE_DIM  # noqa: E402
from safechem_core.ensemble import BcRnnEnsemble, train_ensemble  # noqa: E402
from safechem_core.ensemble.checkpoint import EnsembleCheckpoint, load_checkpoint  # noqa: E402
from safechem_core.ensemble.data import learning_view, previous_commands  # noqa: E402
from safechem_core.ensemble.diagnostics import teacher_forced_actions  # noqa: E402
from safechem_core.ensemble.features import features  # noqa: E402
from tests.ensemble.ensemble_helpers import random_checkpoint, tiny_train_config, write_synthetic  # noqa: E402

EXECUTED = slice(32, 40)  # states' executed_action block (safechem_core.demos.STATE_COLUMNS)


def _episode(seed: int, length: int = 12, with_states: bool = True) -> Episode:
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(length, 29))
    act = rng.normal(size=(length, 8))
    states = None
    if with_states:
        states = rng.normal(size=(length, STATE_DIM))
        states[:, EXECUTED] = act + rng.normal(scale=0.01, size=act.shape)  # noisy execution
    return Episode(name=f"demo_{seed}", obs=obs, actions=act, states=states)


@pytest.mark.parametrize("with_states", [True, False])
def test_previous_command_is_the_executed_one_shifted_and_the_posture_first(
    with_states: bool,
) -> None:
    ep = _episode(0, with_states=with_states)
    prev = previous_commands(ep)
    executed = ep.states[:, 32:39] if ep.states is not None else ep.actions[:, :7]
    np.testing.assert_array_equal(prev[0], ep.obs[0, 9:16])
    np.testing.assert_array_equal(prev[1:], executed[:-1])


def test_learning_view_labels_and_features_against_their_definition() -> None:
    eps = [_episode(s) for s in range(3)]
    view = learning_view(eps, "command_delta", "rel_rot6d_v1", None)
    for ep, v in zip(eps, view):
        assert v.obs.shape == (ep.length, 37 + 7)
        np.testing.assert_allclose(v.obs[:, :37], features("rel_rot6d_v1", ep.obs))
        for t in (0, 1, 11):  # element by element
            prev = ep.obs[0, 9:16] if t == 0 else ep.states[t - 1, 32:39]
            np.testing.assert_allclose(v.obs[t, 37:], prev - ep.obs[t, 9:16])
            np.testing.assert_allclose(v.actions[t, :7], ep.actions[t, :7] - prev)
            assert v.actions[t, 7] == ep.actions[t, 7]  # the gripper stays absolute


def _command_delta(n_members: int = 3) -> EnsembleCheckpoint:
    base, _ = random_checkpoint(n_members=n_members, obs_dim=36)
    cfg = base.config.model_copy(update={"action_frame": "command_delta"})
    return EnsembleCheckpoint(
        config=cfg, tensors=base.tensors, meta=dict(base.meta, raw_obs_dim=29)
    )


def test_estimator_integrates_its_own_mean_and_resets_to_the_posture() -> None:
    est = BcRnnEnsemble(_command_delta(), "h", device="cpu")
    rng = np.random.default_rng(4)
    obs = [rng.normal(size=(4, 29)) for _ in range(3)]
    out0 = est.predict(obs[0])
    # step 0 holds the posture: the members' deltas are relative to the joint positions
    deltas0 = out0.member_actions[:, :, :7] - obs[0][None, :, 9:16]
    out1 = est.predict(obs[1])
    deltas1 = out1.member_actions[:, :, :7] - out0.action[None, :, :7]
    # a member's delta is the same function of its input at every step: the spread across
    # members is the same whichever command it is added to
    np.testing.assert_allclose(out1.sigma2[:, :7], deltas1.var(axis=0), rtol=1e-9, atol=1e-15)
    assert not np.allclose(deltas0, deltas1)  # the inputs differ, so do the deltas
    est.reset(mask=np.array([False, True, False, False]))
    out2 = est.predict(obs[2])
    own = BcRnnEnsemble(_command_delta(), "h", device="cpu")
    fresh = own.predict(obs[2])  # a fresh episode of env 1: relative to its posture again
    np.testing.assert_allclose(out2.action[1], fresh.action[1], rtol=1e-6, atol=1e-9)
    assert not np.allclose(out2.action[0], fresh.action[0])  # env 0 carries its command on


def test_observe_command_replaces_the_mean_and_checks_its_shape() -> None:
    a = BcRnnEnsemble(_command_delta(), "h", device="cpu")
    b = BcRnnEnsemble(_command_delta(), "h", device="cpu")
    rng = np.random.default_rng(5)
    o0, o1 = rng.normal(size=(2, 29)), rng.normal(size=(2, 29))
    a.predict(o0)
    b.predict(o0)
    executed = rng.normal(size=(2, 8))
    b.observe_command(executed)
    shift = b.predict(o1).action[:, :7] - a.predict(o1).action[:, :7]
    assert not np.allclose(shift, 0.0)  # the executed command, not the mean, is the reference
    with pytest.raises(ValueError, match="expected"):
        b.observe_command(np.zeros((3, 8)))


def test_trained_command_delta_round_trips_teacher_forced(tmp_path: Path) -> None:
    path, eps = write_synthetic(tmp_path / "d.hdf5", n_demos=10, length=8, n_valid=2)
    cfg = tiny_train_config(action_frame="command_delta", features="rel_rot6d_v1")
    res = train_ensemble(path, cfg, tmp_path / "d.pt")
    ckpt, digest = load_checkpoint(res.checkpoint)
    assert ckpt.config.action_frame == "command_delta" and ckpt.shape.obs_dim == 44
    est = BcRnnEnsemble(ckpt, digest, device="cpu")
    acts = teacher_forced_actions(est, eps[:2])
    prev = previous_commands(eps[0])
    # teacher-forced, each step's action is relative to the command recorded before it
    view = learning_view(eps[:1], "command_delta", "rel_rot6d_v1", None)[0]
    again = BcRnnEnsemble(ckpt, digest, device="cpu")
    again.reset(n_envs=1)
    for t in range(eps[0].length):
        if t > 0:
            again.observe_command(prev[t][None])
        out = again.predict(eps[0].obs[t][None])
        # one env here, two there: torch may pick another float32 GEMM kernel for another
        # batch size (seen on an AVX-512 machine: 1.5e-8 apart), so float32's tolerance
        np.testing.assert_allclose(out.member_actions[:, 0], acts[0][:, t], rtol=1e-6, atol=1e-7)
    assert view.obs.shape[1] == 44
