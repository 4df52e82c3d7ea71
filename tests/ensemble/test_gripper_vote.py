"""`gripper_vote_m`: the gripper read as the members' vote, not their mean width."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch")

from safechem_core.ensemble.estimator import BcRnnEnsemble
from safechem_core.ensemble.readout import gripper_vote
from safechem_core.errors import ConfigError
from safechem_core.layout import GRIPPER_ACTION, GRIPPER_OPEN_M, OBS_DIM
from tests.ensemble.ensemble_helpers import random_checkpoint


def test_a_majority_above_the_cut_opens_fully() -> None:
    # the stall seen in pick_place: three members part-open, two closed; the mean is 0.046
    widths = np.array([[0.040], [0.051], [0.040], [0.049], [0.050]])
    assert widths.mean() < 0.047
    assert gripper_vote(widths, 0.045)[0] == GRIPPER_OPEN_M


def test_a_minority_keeps_the_closed_members_width() -> None:
    widths = np.array([[0.040, 0.080], [0.041, 0.080], [0.070, 0.030], [0.042, 0.031]])
    got = gripper_vote(widths, 0.045)
    # env 0: one vote of four -> the three closed members' mean; env 1: two of four is no
    # majority -> the mean of the two closed ones
    np.testing.assert_allclose(got, [0.041, 0.0305])


def test_every_member_open_or_closed() -> None:
    np.testing.assert_allclose(gripper_vote(np.full((3, 2), 0.08), 0.05), [0.08, 0.08])
    np.testing.assert_allclose(gripper_vote(np.full((3, 2), 0.04), 0.05), [0.04, 0.04])


def _step(est: BcRnnEnsemble, n_envs: int = 4) -> tuple[np.ndarray, np.ndarray]:
    est.reset(n_envs=n_envs)
    obs = np.random.default_rng(0).normal(0.0, 0.3, (n_envs, OBS_DIM))
    out = est.predict(obs)
    return out.action, out.member_actions


def test_the_estimator_applies_the_vote_to_the_gripper_only() -> None:
    ckpt, _ = random_checkpoint(n_members=5, hidden=8, layers=1, modes=2)
    plain_action, members = _step(BcRnnEnsemble(ckpt, "h"))
    cut = 0.04  # the random members' widths are anywhere; the readout must still be the vote
    voted_action, voted_members = _step(BcRnnEnsemble(ckpt, "h", gripper_vote_m=cut))
    np.testing.assert_array_equal(voted_members, members)  # the members (and sigma2) unchanged
    np.testing.assert_array_equal(
        voted_action[:, :GRIPPER_ACTION], plain_action[:, :GRIPPER_ACTION]
    )
    want = gripper_vote(members[:, :, GRIPPER_ACTION], cut)
    np.testing.assert_allclose(voted_action[:, GRIPPER_ACTION], want)


def test_the_vote_is_part_of_the_identity_thresholds_bind_to() -> None:
    ckpt, _ = random_checkpoint(n_members=3, hidden=8, layers=1, modes=2)
    plain, voted = BcRnnEnsemble(ckpt, "h"), BcRnnEnsemble(ckpt, "h", gripper_vote_m=0.045)
    assert voted.estimator_key == plain.estimator_key + "+gripper_vote=0.045"
    assert any("gripper_vote_m" in d for d in voted.identity.differences(plain.identity))


@pytest.mark.parametrize("bad", [0.0, -0.01, GRIPPER_OPEN_M, 0.2])
def test_a_cut_outside_the_gripper_range_is_refused(bad: float) -> None:
    ckpt, _ = random_checkpoint(n_members=3, hidden=8, layers=1, modes=2)
    with pytest.raises(ConfigError, match="gripper_vote_m"):
        BcRnnEnsemble(ckpt, "h", gripper_vote_m=bad)
