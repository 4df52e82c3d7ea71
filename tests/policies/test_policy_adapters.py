"""Every policy adapter passes the conformance kit, and executes what it says it executes."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import safechem_core  # noqa: E402
from safechem_core.errors import ConfigError  # noqa: E402
from safechem_core.policies import (  # noqa: E402
    ChunkExecution,
    PolicyEnsemble,
    PolicyEnsembleConfig,
    SampledPolicy,
    SampledPolicyConfig,
)
from safechem_core.testing import check_estimator  # noqa: E402
from tests.policies import policy_doubles as pd  # noqa: E402

TEMPORAL = ChunkExecution(mode="temporal_ensemble", temporal_decay=0.1)
RECEDING = ChunkExecution(mode="receding_horizon", n_action_steps=2)
LEROBOT = {"interface": "lerobot", "observation_keys": pd.LEROBOT_KEYS}

ENSEMBLES = {
    "numpy callables": lambda: PolicyEnsemble([pd.linear_member(i) for i in range(3)]),
    "torch modules": lambda: PolicyEnsemble([pd.MlpPolicy(i) for i in range(3)]),
    "recurrent, adapter-held state": lambda: PolicyEnsemble([pd.GruPolicy(i) for i in range(3)]),
    "recurrent, own state": lambda: PolicyEnsemble([pd.CountingPolicy(g) for g in (0.9, 1, 1.1)]),
    "lerobot chunk, temporal": lambda: PolicyEnsemble(
        [pd.LeRobotShaped(i) for i in range(3)],
        PolicyEnsembleConfig(**LEROBOT, action_chunk=TEMPORAL),
    ),
    "lerobot chunk, receding": lambda: PolicyEnsemble(
        [pd.LeRobotShaped(i) for i in range(3)],
        PolicyEnsembleConfig(**LEROBOT, action_chunk=RECEDING),
    ),
    "lerobot select_action": lambda: PolicyEnsemble(
        [pd.LeRobotShaped(i) for i in range(3)],
        PolicyEnsembleConfig(**LEROBOT, lerobot_call="select_action"),
    ),
}

SAMPLED = {
    "explicit noise": lambda: SampledPolicy(pd.GaussianPolicy(), SampledPolicyConfig(n_samples=6)),
    "explicit noise, slot streams": lambda: SampledPolicy(
        pd.GaussianPolicy(), SampledPolicyConfig(n_samples=6, stream_key="slot")
    ),
    "torch global generator": lambda: SampledPolicy(
        pd.GlobalRngPolicy(), SampledPolicyConfig(n_samples=5, sample_with="torch_rng")
    ),
    "MC dropout (train mode kept)": lambda: SampledPolicy(
        pd.DropoutPolicy().train(), SampledPolicyConfig(n_samples=5, sample_with="torch_rng")
    ),
    "lerobot, sampled chunks": lambda: SampledPolicy(
        pd.noisy_lerobot(),
        SampledPolicyConfig(n_samples=4, sample_with="torch_rng", **LEROBOT),
    ),
    "lerobot select_action, sampled": lambda: SampledPolicy(
        pd.noisy_lerobot(),
        SampledPolicyConfig(
            n_samples=3, sample_with="torch_rng", lerobot_call="select_action", **LEROBOT
        ),
    ),
}


@pytest.mark.parametrize("name", list(ENSEMBLES))
def test_ensembles_pass_the_kit(name: str) -> None:
    check_estimator(ENSEMBLES[name], n_steps=8)


@pytest.mark.parametrize("name", list(SAMPLED))
def test_one_stochastic_policy_sampled_passes_the_kit(name: str) -> None:
    check_estimator(SAMPLED[name], n_steps=8)


def test_chunked_numpy_policies_pass_the_kit() -> None:
    def chunker(gain: float) -> object:
        return lambda obs: np.stack([obs[:, :8] * gain * (1 + 0.1 * h) for h in range(4)], 1)

    for execution in (TEMPORAL, RECEDING):
        cfg = PolicyEnsembleConfig(action_chunk=execution)
        check_estimator(lambda cfg=cfg: PolicyEnsemble([chunker(g) for g in (0.9, 1.0, 1.2)], cfg))


def test_registered_estimators_build_from_a_factory() -> None:
    est = safechem_core.create(
        "estimator",
        "policy-ensemble",
        factory="tests.policies.policy_doubles:linear_member",
        n_members=4,
        factory_kwargs={"scale": 0.2},
    )
    assert est.n_members == 4
    check_estimator(
        lambda: safechem_core.create(
            "estimator", "policy-ensemble", factory="tests.policies.policy_doubles:lerobot_member",
            n_members=3, **LEROBOT,
        )
    )  # fmt: skip
    check_estimator(
        lambda: safechem_core.create(
            "estimator", "sampled-policy", factory="tests.policies.policy_doubles:noisy_lerobot",
            n_samples=4, sample_with="torch_rng", **LEROBOT,
        )
    )  # fmt: skip


def _obs(n_steps: int, n_envs: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.cumsum(rng.normal(0, 0.05, (n_steps, n_envs, 29)), axis=0)


def test_temporal_ensembling_matches_acts_formula() -> None:
    """Against the plain loop: a_t = sum_i w_i c_i[t - s_i] / sum_i w_i, w_i = exp(-m i)."""
    m, horizon = 0.3, 4
    w = np.random.default_rng(1).normal(0, 0.3, (29, horizon * 8))

    def policy(obs: np.ndarray) -> np.ndarray:
        return (obs @ w).reshape(-1, horizon, 8)

    cfg = PolicyEnsembleConfig(action_chunk=ChunkExecution(temporal_decay=m))
    est = PolicyEnsemble([policy, lambda o: 2.0 * policy(o)], cfg)
    seq = _obs(9, 2)
    est.reset(n_envs=2)
    chunks = []
    for t, o in enumerate(seq):
        out = est.predict(o)
        chunks.append(policy(o))
        preds = [(s, chunks[s][:, t - s]) for s in range(max(0, t - horizon + 1), t + 1)]
        weights = np.exp(-m * np.arange(len(preds)))  # i = 0: the oldest prediction
        ref = sum(wi * c for wi, (_, c) in zip(weights, preds)) / weights.sum()
        np.testing.assert_allclose(out.member_actions[0], ref, rtol=1e-10)
        np.testing.assert_allclose(out.member_actions[1], 2.0 * ref, rtol=1e-10)
        np.testing.assert_allclose(out.sigma2, np.var([ref, 2 * ref], axis=0), rtol=1e-9)


def test_receding_horizon_executes_n_action_steps_then_replans() -> None:
    calls: list[int] = []

    def policy(obs: np.ndarray) -> np.ndarray:
        calls.append(obs.shape[0])
        return obs[:, None, :8] + np.arange(3)[None, :, None]  # chunk step h adds h

    cfg = PolicyEnsembleConfig(action_chunk=RECEDING)
    est = PolicyEnsemble([policy, policy], cfg)
    seq = _obs(5, 2)
    est.reset(n_envs=2)
    outs = [est.predict(o).action for o in seq]
    np.testing.assert_allclose(outs[1], seq[0][:, :8] + 1)  # second action of the first chunk
    np.testing.assert_allclose(outs[2], seq[2][:, :8])  # replanned at step 2
    mask = np.array([True, False])
    est.reset(mask=mask)
    calls.clear()
    est.predict(seq[0])  # only env 0 needs a chunk: the policy sees one row
    assert calls == [1, 1]


def test_sampled_streams_do_not_depend_on_the_slot_or_batch_size() -> None:
    """stream_key="episode": an episode's samples are the same alone or in slot 2 of 3

    (up to float32 round-off: the torch policy sees batches of different sizes)."""
    cfg = SampledPolicyConfig(n_samples=5)
    seq = _obs(6, 3)
    batched = SampledPolicy(pd.GaussianPolicy(), cfg)
    batched.reset(n_envs=3)
    alone = SampledPolicy(pd.GaussianPolicy(), cfg)
    alone.reset(n_envs=1)
    for o in seq:
        a, b = batched.predict(o), alone.predict(o[2:3])
        np.testing.assert_allclose(a.member_actions[:, 2], b.member_actions[:, 0], atol=1e-6)
    assert np.all(a.sigma2 > 0)


def test_mc_dropout_samples_disagree_and_ensemble_members_are_put_in_eval_mode() -> None:
    est = SAMPLED["MC dropout (train mode kept)"]()
    est.reset(n_envs=2)
    assert est.predict(_obs(1, 2)[0] + 1.0).sigma2.max() > 0
    members = [pd.DropoutPolicy().train() for _ in range(2)]
    PolicyEnsemble(members)
    assert not any(m.training for m in members)


def test_sampled_policy_leaves_torchs_global_generator_alone() -> None:
    est = SAMPLED["torch global generator"]()
    torch.manual_seed(11)
    expected = torch.rand(3)
    torch.manual_seed(11)
    est.reset(n_envs=2)
    est.predict(_obs(1, 2)[0])
    assert torch.equal(torch.rand(3), expected)


def test_sampled_policy_seeds_the_cpu_generator_alone(monkeypatch: pytest.MonkeyPatch) -> None:
    # torch.manual_seed also seeds CUDA and XPU lazily, formatting a stack trace for each (0.4
    # ms a call, once per env and step); on the CPU the default generator is all there is
    expected = SAMPLED["torch global generator"]()
    expected.reset(n_envs=2)
    seq = _obs(3, 2)
    want = [expected.predict(o).member_actions for o in seq]

    def refuse(seed: int) -> None:
        raise AssertionError("torch.manual_seed called by a CPU policy's step")

    est = SAMPLED["torch global generator"]()  # the double seeds its weights when built
    monkeypatch.setattr(torch, "manual_seed", refuse)
    est.reset(n_envs=2)
    for o, w in zip(seq, want):
        np.testing.assert_array_equal(est.predict(o).member_actions, w)


def test_thresholds_bind_to_the_parameters() -> None:
    a = PolicyEnsemble([pd.MlpPolicy(i) for i in range(3)])
    b = PolicyEnsemble([pd.MlpPolicy(i) for i in range(3)])
    c = PolicyEnsemble([pd.MlpPolicy(i + 1) for i in range(3)])
    assert a.estimator_key == b.estimator_key != c.estimator_key
    assert a.estimator_key is not None and a.estimator_key.endswith("+members=3")
    assert PolicyEnsemble([pd.linear_member(i) for i in range(2)]).estimator_key is None


def test_a_bare_reset_is_called_but_cannot_restart_one_env() -> None:
    class Bare:
        resets = 0

        def reset(self) -> None:
            self.resets += 1

        def __call__(self, obs: np.ndarray) -> np.ndarray:
            return obs[:, :8]

    members = [Bare(), Bare()]
    est = PolicyEnsemble(members)
    est.reset(n_envs=2)
    est.reset(mask=np.array([True, True]))
    assert members[0].resets == 2
    with pytest.raises(ConfigError, match="reset\\(\\) without a mask"):
        est.reset(mask=np.array([True, False]))


def test_errors_name_the_fix() -> None:
    with pytest.raises(ConfigError, match="no policies"):
        PolicyEnsemble([])
    single = PolicyEnsemble([pd.linear_member(0)])  # the size-1 baseline: zero variance
    assert not single.predict(np.ones((2, 29))).sigma2.any()
    with pytest.raises(ValueError, match="observation_keys"):
        PolicyEnsembleConfig(interface="lerobot")
    with pytest.raises(ValueError, match="unknown or no blocks"):
        PolicyEnsembleConfig(interface="lerobot", observation_keys={"observation.state": ["x"]})
    chunky = PolicyEnsemble([lambda o: np.zeros((o.shape[0], 3, 8))] * 2)
    with pytest.raises(ValueError, match="set action_chunk"):
        chunky.predict(np.zeros((1, 29)))
    with pytest.raises(ConfigError, match="cannot be imported"):
        safechem_core.create("estimator", "sampled-policy", factory="no_such_mod:f")
    with pytest.raises(ConfigError, match="needs factory"):
        safechem_core.create("estimator", "policy-ensemble")


def test_the_core_imports_without_torch() -> None:
    code = (
        "import sys, safechem_core, safechem_core.policies, safechem_core.builtin;"
        "assert 'torch' not in sys.modules, 'torch was imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
