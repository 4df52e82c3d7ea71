"""Settings of the policy adapters (torch-free: the registry imports these at start-up).

One model per registered estimator: ``policy-ensemble`` (M user policies) and
``sampled-policy`` (one stochastic policy sampled K times). Both share how a policy is
called (`PolicyCallSettings`): its interface, the observation keys of a LeRobot-shaped
policy, and how an action chunk is executed (`ChunkExecution`).
"""

from __future__ import annotations

from typing import Any, ClassVar, Literal

from pydantic import Field, model_validator

from ..layout import OBS_SLICES
from ..schemas import StrictModel

ChunkMode = Literal["temporal_ensemble", "receding_horizon"]
Interface = Literal["callable", "lerobot"]
LeRobotCall = Literal["predict_action_chunk", "select_action"]
SampleWith = Literal["noise", "torch_rng"]
StreamKey = Literal["episode", "slot"]


class ChunkExecution(StrictModel):
    """How a chunk of H actions per call becomes one executed action per control step.

    ``temporal_ensemble`` (ACT): the policy is queried every step; the action executed at step
    t is the weighted mean of every chunk's prediction for t, weight ``exp(-temporal_decay *
    i)`` with i = 0 the oldest prediction. ``receding_horizon`` (diffusion policy): a chunk is
    queried, its first `n_action_steps` actions are executed, then the next chunk.
    Per member (or sample) the chunk is executed on its own; sigma2 is the variance across
    members of the step actually executed.
    """

    mode: ChunkMode = Field("temporal_ensemble", description="chunk execution scheme")
    n_action_steps: int | None = Field(
        None,
        ge=1,
        description="receding_horizon: actions executed per chunk (None: the whole chunk)",
    )
    temporal_decay: float = Field(
        0.01, ge=0.0, description="temporal_ensemble: ACT's m in exp(-m i), per step"
    )


class PolicyCallSettings(StrictModel):
    """How the adapter calls a user's policy (shared by both policy estimators).

    A ``callable`` policy maps observations `(B, 29)` (a float32 tensor on `device` for a
    `torch.nn.Module`, a float64 numpy array otherwise) to actions `(B, 8)`, or to chunks
    `(B, H, 8)` when `action_chunk` is set. A ``lerobot`` policy has ``reset()``,
    ``select_action(batch)`` and ``predict_action_chunk(batch)`` on a dict of tensors built
    from the observation by `observation_keys`.
    """

    interface: Interface = Field("callable", description="'callable' or 'lerobot'")
    observation_keys: dict[str, list[str]] | None = Field(
        None,
        description=(
            "lerobot: batch key -> the observation blocks concatenated into it, in order, e.g. "
            "{'observation.state': ['joint_pos', 'gripper']}; blocks: " + ", ".join(OBS_SLICES)
        ),
    )
    lerobot_call: LeRobotCall = Field(
        "predict_action_chunk",
        description=(
            "lerobot: 'predict_action_chunk' (the adapter executes the chunks; exact per-env "
            "resets) or 'select_action' (the policy's own queue; one shallow copy per env)"
        ),
    )
    action_chunk: ChunkExecution | None = Field(
        None, description="set when the policy returns chunks (B, H, 8); None: one action"
    )
    device: str = Field("cpu", description="torch device of the policy's inputs")
    policy_id: str | None = Field(
        None,
        description=(
            "names the policy version thresholds bind to (None: a hash of its torch "
            "parameters; a plain callable without parameters then names none)"
        ),
    )

    @model_validator(mode="after")
    def _consistent(self) -> PolicyCallSettings:
        if self.interface == "lerobot":
            keys = self.observation_keys
            if not keys:
                raise ValueError(
                    "interface='lerobot' needs observation_keys, e.g. {'observation.state': "
                    "['joint_pos', 'gripper']}"
                )
            for key, blocks in keys.items():
                bad = [b for b in blocks if b not in OBS_SLICES]
                if bad or not blocks:
                    raise ValueError(
                        f"observation_keys[{key!r}] = {blocks}: unknown or no blocks {bad}; "
                        f"use blocks of {list(OBS_SLICES)}"
                    )
            if self.lerobot_call == "predict_action_chunk" and self.action_chunk is None:
                # the chunk is the point of predict_action_chunk: ACT's default execution
                object.__setattr__(self, "action_chunk", ChunkExecution())
            if self.lerobot_call == "select_action" and self.action_chunk is not None:
                raise ValueError(
                    "lerobot_call='select_action' returns one action per step (the policy "
                    "executes its own chunks); drop action_chunk or use predict_action_chunk"
                )
        elif self.observation_keys is not None:
            raise ValueError("observation_keys is for interface='lerobot'; drop it")
        return self


class _FactorySettings(StrictModel):
    factory: str | None = Field(
        None,
        pattern=r"^[A-Za-z_][\w.]*:[A-Za-z_][\w.]*$",
        description="'module:attribute' that builds the policy (see the estimator's docs)",
    )
    factory_kwargs: dict[str, Any] = Field(
        default_factory=dict, description="keyword arguments passed to the factory"
    )


class PolicyEnsembleConfig(PolicyCallSettings, _FactorySettings):
    """Settings of ``policy-ensemble``: M deterministic user policies as one ensemble.

    With `factory`, ``factory(index, **factory_kwargs)`` is called for index 0..M-1 and
    returns member `index` (e.g. loads its checkpoint).
    """

    size_field: ClassVar[str] = "n_members"

    n_members: int = Field(
        5, ge=1, le=256, description="ensemble size M (1: zero variance, the size-1 baseline)"
    )


class SampledPolicyConfig(PolicyCallSettings, _FactorySettings):
    """Settings of ``sampled-policy``: one stochastic policy, K samples per step.

    With `factory`, ``factory(**factory_kwargs)`` returns the policy. ``sample_with='noise'``:
    the policy is called as ``policy(obs, noise)`` with standard normal `noise` of shape
    ``(B, *noise_shape)`` drawn from the env's stream (one batched call); ``'torch_rng'``: the
    policy samples from torch's global generator, which the adapter seeds from the env's
    stream around a call per env (the policy's own code stays untouched, e.g. a diffusion
    policy).
    """

    size_field: ClassVar[str] = "n_samples"

    n_samples: int = Field(
        8, ge=1, le=1024, description="samples per step K, the members (1: zero variance)"
    )
    seed: int = Field(0, ge=0, description="base seed of every env's random stream")
    sample_with: SampleWith = Field("noise", description="'noise' or 'torch_rng'")
    noise_shape: list[int] = Field(
        default_factory=lambda: [8], description="sample_with='noise': shape per batch row"
    )
    stream_key: StreamKey = Field(
        "episode",
        description=(
            "what seeds an env's stream at each reset: 'episode' (the episode's first "
            "observation: distinct episodes draw distinct noise, whatever slot or n_envs) or "
            "'slot' (the env index: every episode in a slot draws the same noise)"
        ),
    )

    @model_validator(mode="after")
    def _noise_shape_positive(self) -> SampledPolicyConfig:
        if any(int(d) < 1 for d in self.noise_shape):
            raise ValueError(f"noise_shape={self.noise_shape}: every dimension must be >= 1")
        return self
