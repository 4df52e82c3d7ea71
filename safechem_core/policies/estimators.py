"""Your policy as an `UncertaintyEstimator`: M policies as an ensemble, or one sampled K times.

    est = PolicyEnsemble([policy_a, policy_b, policy_c])             # 3 members
    est = SampledPolicy(stochastic_policy, SampledPolicyConfig(n_samples=8))
    shield = Shield(est, switcher, backup, thresholds)

Both are batched over envs (one call per member per step for an ensemble; one call per step
for a sampled policy with explicit noise), keep each member's recurrent state and chunk
buffers per env, and take sigma2 as the variance across members / samples of the action each
would execute (paper Eq. 2), the action being their mean. How a policy may be shaped:
`safechem_core.policies.members` (callables, torch modules, recurrent) and
`safechem_core.policies.lerobot` (LeRobot-shaped); chunks: `safechem_core.policies.chunking`.
"""

from __future__ import annotations

import abc
import hashlib
import importlib
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..interfaces import EstimatorOutput, UncertaintyEstimator
from ..layout import ACTION_DIM
from ..settings import settings_model
from ..uncertainty import ensemble_variance
from .chunking import ChunkExecutor
from .config import PolicyCallSettings, PolicyEnsembleConfig, SampledPolicyConfig
from .lerobot import LeRobotMember
from .members import Member, check_obs
from .streams import EnvStreams


def resolve_factory(ref: str, field: str = "factory") -> Callable[..., Any]:
    """Import ``"module:attribute"`` (dots allowed in the attribute)."""
    module_name, _, attr = ref.partition(":")
    try:
        obj: Any = importlib.import_module(module_name)
        for part in attr.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError) as exc:
        raise ConfigError(
            f"{field}={ref!r} cannot be imported ({type(exc).__name__}: {exc}). Fix: name an "
            "importable 'module:attribute' (is the module on sys.path?)"
        ) from None
    if not callable(obj):
        raise ConfigError(f"{field}={ref!r} is a {type(obj).__name__}, not callable")
    return obj


def _make_member(
    policy: Any, cfg: PolicyCallSettings, *, sampled: bool, deterministic: bool, what: str
) -> Any:
    if cfg.interface == "lerobot":
        assert cfg.observation_keys is not None  # the config validator ensures it
        return LeRobotMember(
            policy,
            observation_keys=cfg.observation_keys,
            call=cfg.lerobot_call,
            device=cfg.device,
            deterministic=deterministic,
            what=what,
        )
    return Member(
        policy, device=cfg.device, sampled=sampled, deterministic=deterministic, what=what
    )


def _parameter_digest(policies: Sequence[Any]) -> str | None:
    """sha256 over every torch parameter and buffer of the policies (None: none has any)."""
    h = hashlib.sha256()
    found = False
    for p in policies:
        state_dict = getattr(p, "state_dict", None)
        if not callable(state_dict):
            continue
        for name, tensor in sorted(state_dict().items()):
            found = True
            h.update(name.encode())
            h.update(tensor.detach().to("cpu").contiguous().numpy().tobytes())
    return h.hexdigest() if found else None


class PolicyEstimator(UncertaintyEstimator, abc.ABC):
    """What both adapters share: validation, resets, chunk execution, mean and variance."""

    config: PolicyCallSettings

    def __init__(self, config: PolicyCallSettings, n_members: int) -> None:
        self.n_members = int(n_members)
        self.action_dim = ACTION_DIM
        self.n_envs = 0
        self._chunks = (
            ChunkExecutor(config.action_chunk, n_members) if config.action_chunk else None
        )

    @abc.abstractmethod
    def _reset_rows(self, n_envs: int | None, mask: np.ndarray | None) -> None:
        """Reset the members' per-row state (and random streams)."""

    @abc.abstractmethod
    def _outputs(self, obs: np.ndarray, envs: np.ndarray) -> np.ndarray:
        """`(M, len(envs), A)` or `(M, len(envs), H, A)` for the envs `envs`."""

    def _identity(self, policies: Sequence[Any], extra: str) -> str | None:
        digest = self.config.policy_id or _parameter_digest(policies)
        if digest is None:
            return None
        settings = self.config.model_dump_json(exclude={"factory_kwargs"})
        tail = hashlib.sha256((settings + extra).encode()).hexdigest()[:12]
        return f"policy-{digest[:32]}-{tail}+members={self.n_members}"

    def reset(self, n_envs: int | None = None, mask: np.ndarray | None = None) -> None:
        """Clear every env (resizing to `n_envs`), or only the envs in `mask`."""
        if n_envs is None and mask is not None:
            m = np.asarray(mask, dtype=bool)
            if m.shape != (self.n_envs,):
                raise ValueError(
                    f"reset mask has shape {m.shape}, expected ({self.n_envs},). Fix: pass "
                    "one bool per env, or call reset(n_envs=...) first"
                )
            self._reset_rows(None, m)
            if self._chunks is not None:
                self._chunks.reset(mask=m)
            return
        n = self.n_envs if n_envs is None else int(n_envs)
        if n < 1:
            raise ValueError(f"n_envs={n_envs}: need at least one env (reset(n_envs=...))")
        self.n_envs = n
        self._reset_rows(n, None)
        if self._chunks is not None:
            self._chunks.reset(n_envs=n)

    def predict(self, obs: np.ndarray) -> EstimatorOutput:
        """One step for every env: `action` `(n, 8)` the members' mean, `sigma2` `(n, 8)`
        their variance, `member_actions` `(M, n, 8)`; float64, in the env's units."""
        x = check_obs(obs, self.n_envs)
        if self.n_envs == 0:
            self.reset(n_envs=x.shape[0])
        if self._chunks is None:
            acts = self._outputs(x, np.arange(self.n_envs))
            self._expect(acts, 3)
        else:
            due = self._chunks.due()
            if len(due):
                chunks = self._outputs(x[due], due)
                self._expect(chunks, 4)
                self._chunks.push(due, chunks)
            acts = self._chunks.pop()
        return EstimatorOutput(
            action=acts.mean(axis=0), sigma2=ensemble_variance(acts), member_actions=acts
        )

    def _expect(self, out: np.ndarray, ndim: int) -> None:
        if out.ndim != ndim or out.shape[-1] != self.action_dim:
            want = "(B, 8)" if ndim == 3 else "(B, H, 8)"
            fix = (
                "set action_chunk in the config for a chunk policy"
                if ndim == 3
                else "drop action_chunk for a policy returning one action"
            )
            raise ValueError(
                f"the policy returned shape {out.shape[1:]} per member, expected {want}. Fix: {fix}"
            )


class PolicyEnsemble(PolicyEstimator):
    """M deterministic policies (callables, torch modules, LeRobot-shaped) as an ensemble.

    Args:
        policies: the M members, each called on the whole batch of envs (M = 1 has zero
            variance: the pipeline's size-1 baseline; the shield never switches on it).
        config: `PolicyEnsembleConfig` (how they are called; `factory` is unused here, and
            n_members is the number of `policies`); None: validated from `fields`.
        **fields: the config's fields by name, e.g. ``interface="lerobot"``.
    """

    def __init__(
        self,
        policies: Sequence[Any],
        config: PolicyEnsembleConfig | None = None,
        **fields: Any,
    ) -> None:
        if len(policies) < 1:
            raise ConfigError(
                "PolicyEnsemble got no policies. Fix: pass M >= 2 members (M = 1 has zero "
                "variance: the shield then never switches on uncertainty), or sample one "
                "stochastic policy with SampledPolicy"
            )
        if config is None:
            fields = {"n_members": len(policies), **fields}
        cfg = settings_model(PolicyEnsembleConfig, config, fields, "PolicyEnsemble")
        # M is the number of policies given (the registry's factory builds n_members of them)
        self.config = cfg.model_copy(update={"n_members": len(policies)})
        super().__init__(self.config, len(policies))
        self.members = [
            _make_member(p, self.config, sampled=False, deterministic=True, what=f"member {i}")
            for i, p in enumerate(policies)
        ]
        self.estimator_key = self._identity(policies, "ensemble")

    @classmethod
    def from_config(cls, config: PolicyEnsembleConfig) -> PolicyEnsemble:
        """The registry's factory: ``factory(index, **factory_kwargs)`` builds member index."""
        if config.factory is None:
            raise ConfigError(
                "policy-ensemble needs factory='module:attribute' (called as factory(index, "
                "**factory_kwargs) for each member). Fix: set factory in the estimator config"
            )
        build = resolve_factory(config.factory)
        policies = [build(i, **config.factory_kwargs) for i in range(config.n_members)]
        return cls(policies, config)

    def _reset_rows(self, n_envs: int | None, mask: np.ndarray | None) -> None:
        for member in self.members:
            member.reset(n_envs, mask)

    def _outputs(self, obs: np.ndarray, envs: np.ndarray) -> np.ndarray:
        return np.stack([member(obs, envs) for member in self.members])


class SampledPolicy(PolicyEstimator):
    """One stochastic policy sampled K times per step; the K samples are the members.

    Every env draws from its own random stream, restarted at each reset of that env
    (`safechem_core.policies.streams`), so outputs are a function of the observations since
    the last reset and a masked reset is a fresh episode. Row ``k * n_envs + i`` of the
    policy's batch (and of its recurrent state) is sample k of env i.

    Args:
        policy: the stochastic policy (see `SampledPolicyConfig` for ``sample_with``).
        config: `SampledPolicyConfig`; None: validated from `fields`.
        **fields: the config's fields by name, e.g. ``n_samples=8, seed=1``.
    """

    config: SampledPolicyConfig

    def __init__(
        self, policy: Any, config: SampledPolicyConfig | None = None, **fields: Any
    ) -> None:
        self.config = settings_model(SampledPolicyConfig, config, fields, "SampledPolicy")
        super().__init__(self.config, self.config.n_samples)
        sampled = self.config.sample_with == "noise" and self.config.interface == "callable"
        if self.config.sample_with == "noise" and self.config.interface == "lerobot":
            raise ConfigError(
                "sample_with='noise' passes the noise as an argument, which a LeRobot-shaped "
                "policy does not take. Fix: use sample_with='torch_rng'"
            )
        # the module's train / eval mode is left as given: MC dropout is a sampled policy too
        self.member = _make_member(
            policy, self.config, sampled=sampled, deterministic=False, what="the policy"
        )
        self.streams = EnvStreams(self.config.seed, self.config.stream_key)
        self.estimator_key = self._identity([policy], "sampled")

    @classmethod
    def from_config(cls, config: SampledPolicyConfig) -> SampledPolicy:
        """The registry's factory: ``factory(**factory_kwargs)`` builds the policy."""
        if config.factory is None:
            raise ConfigError(
                "sampled-policy needs factory='module:attribute' (called as "
                "factory(**factory_kwargs)). Fix: set factory in the estimator config"
            )
        return cls(resolve_factory(config.factory)(**config.factory_kwargs), config)

    def _reset_rows(self, n_envs: int | None, mask: np.ndarray | None) -> None:
        k = self.n_members
        self.streams.reset(n_envs, mask)
        if n_envs is not None:
            self.member.reset(k * n_envs)
        else:
            assert mask is not None
            self.member.reset(mask=np.tile(mask, k))

    def _rows(self, env: int) -> np.ndarray:
        return env + self.n_envs * np.arange(self.n_members)

    def _outputs(self, obs: np.ndarray, envs: np.ndarray) -> np.ndarray:
        k, r = self.n_members, len(envs)
        if self.config.sample_with == "noise":
            shape = tuple(self.config.noise_shape)
            noise = np.stack(
                [self.streams.generator(int(e), obs[j]).standard_normal((k, *shape))
                 for j, e in enumerate(envs)],
                axis=1,
            )  # fmt: skip
            rows = (envs[None, :] + self.n_envs * np.arange(k)[:, None]).reshape(-1)
            out = self.member(np.tile(obs, (k, 1)), rows, noise.reshape(k * r, *shape))
            return out.reshape(k, r, *out.shape[1:])
        import torch

        samples = []
        dev = torch.device(self.config.device)
        # a CUDA policy draws from the device's generator: fork (and restore) that one too
        devices = [dev.index or 0] if dev.type == "cuda" else []
        for j, e in enumerate(envs):
            seed = int(self.streams.generator(int(e), obs[j]).integers(2**63 - 1))
            # the policy draws from torch's global generator: seed it from this env's stream
            # and restore it afterwards, so the user's other torch code sees no difference
            with torch.random.fork_rng(devices=devices):
                if devices:
                    torch.manual_seed(seed)
                else:
                    # the CPU generator alone: torch.manual_seed also seeds CUDA and XPU
                    # lazily, formatting a stack trace for each (0.4 ms a call, against 2 us)
                    torch.default_generator.manual_seed(seed)
                samples.append(self.member(np.repeat(obs[j : j + 1], k, axis=0), self._rows(e)))
        return np.stack(samples, axis=1)
