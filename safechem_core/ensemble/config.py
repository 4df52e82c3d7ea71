"""Settings of the BC-RNN ensemble: training config, presets and the estimator's load config.

Torch-free on purpose: the plugin registry and the CLI import this module to validate settings
and list presets without importing torch.
"""

from __future__ import annotations

from typing import Any, ClassVar, Literal

from pydantic import AliasChoices, Field, field_validator

from ..errors import ConfigError
from ..layout import GRIPPER_OPEN_M
from ..schemas import StrictModel, validate_model
from .features import FeatureSet

Strategy = Literal["auto", "sequential", "grouped", "processes"]
ActionMode = Literal["best_mode", "mixture_mean"]
ActionFrame = Literal["absolute", "joint_delta", "joint_delta_vel", "command_delta"]
LrSchedule = Literal["constant", "cosine"]


class BcRnnTrainConfig(StrictModel):
    """How to train an ensemble of robomimic-style BC-RNN-GMM policies.

    Defaults are the paper's (the SAFE-CHEM paper, "Experimental setup": 15 members, 2-layer
    LSTM of hidden 400, sequences of 16, GMM with 10 modes, Adam 1e-4, batch 100, 1000 epochs,
    25 % subsets); the presets in `PRESETS` scale them down for CPUs.
    """

    n_members: int = Field(15, ge=1, le=256, description="ensemble size M")
    hidden_dim: int = Field(400, ge=1, le=8192, description="LSTM hidden units per layer")
    n_layers: int = Field(2, ge=1, le=8, description="stacked LSTM layers")
    n_modes: int = Field(10, ge=1, le=128, description="GMM mixture components")
    seq_length: int = Field(16, ge=1, le=1024, description="training sequence length (steps)")
    min_std: float = Field(
        1e-4, gt=0.0, description="floor added to the softplus GMM std (normalised action units)"
    )
    lr: float = Field(1e-4, gt=0.0, le=1.0, description="Adam learning rate")
    weight_decay: float = Field(0.0, ge=0.0, description="Adam L2 weight decay")
    max_grad_norm: float | None = Field(None, gt=0.0, description="gradient clipping (None: off)")
    lr_schedule: LrSchedule = Field(
        "constant",
        description="'constant' (the paper's) or 'cosine': linear warm-up over lr_warmup_steps, "
        "then a cosine decay to lr * lr_final_fraction at the member's last gradient step",
    )
    lr_warmup_steps: int = Field(0, ge=0, description="cosine schedule: warm-up steps")
    vel_input_noise: float = Field(
        0.0,
        ge=0.0,
        description="std of Gaussian noise added to the joint-velocity inputs of every training "
        "batch (normalised units; 0: off). It shrinks the members' reliance on the velocity "
        "(regression dilution): the demos' label follows the servo lag g * qdot, and a policy "
        "that copies it feeds its own velocity back into its command",
    )
    vel_input_scale: float = Field(
        0.0,
        ge=0.0,
        lt=1.0,
        description="half-width s of a per-sequence gain on the joint-velocity inputs of every "
        "training batch: each sequence's velocities (in rad/s, before normalising) are "
        "multiplied by one factor drawn log-uniformly from [exp(-s), exp(s)] (0: off). Two "
        "engines can report the same motion's velocity with a gain between them (3-6 % on "
        "the FP3's joints 1-4, PyBullet against MuJoCo). At 0.1 it did not help insertion's "
        "transfer to PyBullet (19 against 22 %); dropping the velocities did "
        "(features='rel_rot6d_fine_novel_v1')",
    )
    lr_final_fraction: float = Field(
        0.05, ge=0.0, le=1.0, description="cosine schedule: the final learning rate / lr"
    )
    batch_size: int = Field(100, ge=1, description="sequences per gradient step, per member")
    epochs: int = Field(1000, ge=1, description="training epochs")
    steps_per_epoch: int | None = Field(
        100,
        ge=1,
        description="gradient steps per epoch (robomimic's epoch_every_n_steps = 100); None: "
        "one pass over the member's training windows",
    )
    subset_fraction: float = Field(
        0.25, gt=0.0, le=1.0, description="fraction of the train demos each member sees"
    )
    seed: int = Field(0, ge=0, description="base seed; member m uses the seed sequence (seed, m)")
    action_frame: ActionFrame = Field(
        "absolute",
        description="what the members learn for the 7 joint targets: 'absolute' (the recorded "
        "targets, rad) or 'joint_delta' (target minus the observed joint position, rad; the "
        "estimator adds the joint position back, so its actions and variances stay absolute). "
        "'joint_delta_vel': target minus (joint position + g * joint velocity), g per joint "
        "the least-squares gain of target - joint_pos on the joint velocity over the training "
        "demos (about kv/kp of the servos plus their lag; stored in the checkpoint): the "
        "members learn only what copying the velocity does not already give. "
        "'command_delta': target minus the previous executed command (how far the servo's "
        "set-point moves this step; the members also read previous command - joint position, "
        "7 features appended; the estimator keeps each env's last command): copying the "
        "velocity then moves the set-point on at the speed it has instead of feeding the "
        "velocity back into a position error. "
        "The gripper width is absolute in all. The joint frames need the 29-D layout "
        "observations",
    )
    vel_gain_scale: float = Field(
        1.0,
        gt=0.0,
        le=1.0,
        description="joint_delta_vel: the reference's velocity gain is this fraction of the "
        "fitted one. Below kv/kp over the fitted gain (about 0.85 on the FP3) the part of the "
        "command that follows the measured velocity leaves the servo positive damping; with "
        "features that omit the velocity it is the only such part",
    )
    chunk_length: int = Field(
        1,
        ge=1,
        le=64,
        description="targets each member predicts per step: the next chunk_length actions, "
        "each relative to the reference of the step that predicts them (action chunks as in "
        "ACT, Zhao et al. 2023); the estimator executes them with temporal ensembling "
        "(BcRnnEnsembleConfig.chunk_decay). 1: one target per step, robomimic's BC-RNN",
    )
    features: FeatureSet = Field(
        "raw",
        description="the observation features the members read (safechem_core.ensemble."
        "features): 'raw' (the observation as it is) or 'rel_rot6d_v1' (37 floats: the 6-D "
        "rotation instead of the TCP quaternion, object - TCP and goal - object appended)",
    )
    std_floor: float = Field(
        1e-3, gt=0.0, description="floor on the obs/action standard deviation for normalising"
    )
    device: str = Field("auto", description="'auto' (CUDA when present), 'cpu', 'cuda', 'cuda:1'")
    strategy: Strategy = Field(
        "auto",
        description="'sequential' (member by member, fused nn.LSTM), 'grouped' (all members in "
        "one stacked-weight bmm computation), 'processes' (members spread over worker "
        "processes), 'auto' (the fastest measured for the device: see bench/bench_ensemble.py)",
    )
    n_workers: int | None = Field(
        None,
        ge=1,
        description="worker processes for strategy 'processes' (None: the fewest that "
        "finish soonest on the CPU cores, e.g. 5 for 5 members on 2 cores, 2 for 4)",
    )
    num_threads: int | None = Field(
        None,
        ge=1,
        description="torch CPU threads in the training process, and at most this many in each "
        "worker of strategy='processes' (None: the CPU count; a worker: its share of the cores)",
    )
    valid_every: int = Field(1, ge=1, description="validation loss every this many epochs")
    snapshot_every: int | None = Field(
        None,
        ge=1,
        description="also keep every member's weights every this many epochs, written as "
        "<checkpoint stem>.snapshots/epoch_NNNN.pt (candidates for `safechem-shield select`, "
        "checkpoint selection by validation rollouts); None: the final weights only",
    )
    valid_max_windows: int = Field(
        2000, ge=1, description="at most this many mask/valid windows per validation (seeded)"
    )
    train_filter_key: str | None = Field(
        "train", description="mask/<key> of the training demos (falls back to all demos)"
    )
    valid_filter_key: str | None = Field(
        "valid", description="mask/<key> of the validation demos (skipped when absent)"
    )
    obs_keys: dict[str, list[str]] | None = Field(
        None,
        description="layout block -> dataset keys, e.g. {'tcp_pose': ['robot0_eef_pos', "
        "'robot0_eef_quat[3,0,1,2]']}",
    )

    @field_validator("device")
    @classmethod
    def _device_valid(cls, v: str) -> str:
        if v in ("auto", "cpu", "cuda") or (v.startswith("cuda:") and v[5:].isdigit()):
            return v
        raise ValueError(f"device {v!r} is not 'auto', 'cpu', 'cuda' or 'cuda:<index>'")


#: named starting points; every field can be overridden (`train_config`). On the shared 2-core
#: machine one torch thread trained ~8x faster than two (bench/bench_ensemble.py: threads fight
#: the other tenants), so the CPU presets pin num_threads=1.
PRESETS: dict[str, dict[str, Any]] = {
    # The README demo: 450 demos, 357 s of training on 2 idle cores (timed from a fresh
    # clone, docs/results/quick_budget/). The 2 x 128 LSTM of
    # the cpu preset (2 x 64 lifted in 1 of 48 validation episodes), and many small steps
    # rather than few large ones: at about the same number of sequences, batch 100 x 3,000
    # steps lifted in 22.9 % of 96 validation episodes (on older 2 ms demos), and on the
    # demo's own 50 x 6,000 in 60.4 % of 48, 32 x 9,000 in
    # 77.1 % and 16 x 11,000 (this preset) in 72.9 %; one worker process a member
    # (`strategies.balanced_workers` on 2 cores), one thread each. joint_delta actions, the
    # 37-D relative features, half-demo subsets, a cosine schedule with clipped gradients
    # (docs/results/policy_recipe.md: what each bought)
    "quick": {
        "n_members": 5,
        "action_frame": "joint_delta",
        "features": "rel_rot6d_v1",
        "hidden_dim": 128,
        "n_modes": 5,
        "lr": 1e-3,
        "lr_schedule": "cosine",
        "max_grad_norm": 1.0,
        "epochs": 220,
        "steps_per_epoch": 50,
        "batch_size": 16,
        "subset_fraction": 0.5,
        "strategy": "processes",
        "num_threads": 1,
        "valid_every": 44,
    },
    # Until 2026-12-17 (morning): 15 members, raw 29-D features, constant lr, 25 % subsets,
    # 1,500 steps: lift alone 45-55 %, pick_place and insertion 0 % (docs/results/cpu_run/);
    # then the quick preset's changes at 3,000 steps: lift 31 % (docs/results/cpu_run_v2/);
    # then 9,000 steps of batch 100: lift 95 %, pick_place 83 % (docs/results/cpu_recipe_9k/),
    # insertion 13 % (docs/results/physics_step/). Until 2026-12-18 (morning) that recipe;
    # now the relative vectors also at millimetre scale (rel_rot6d_fine_v1: insertion's
    # alignment, 2-5 mm off the slot's axis before) and batch 32 x 28,000 steps (about the
    # same sequences; the small-batch lesson of the quick preset): 25.8 min of training for
    # 900 insertion demos on 2 cores (docs/results/insertion_recipe/). 5 members (the
    # paper's sizes 1/5/10/15 need --members 15: 3x the time), one worker process a member,
    # a snapshot every 70 epochs for `safechem-shield select` / `demo --select-episodes`.
    # Since 2026-12-18 (afternoon) the velocities are read as the control step's finite
    # difference of the joint positions (rel_rot6d_fine_fdvel_v1), on which MuJoCo and
    # PyBullet agree: PyBullet insertion 98 % against 22 % with the engines' velocity readings
    # (rel_rot6d_fine_v1), and no velocities at all (80 %) made the envelope reject the
    # commands as too fast in 69 % of MuJoCo lift episodes (docs/results/cpu_recipe_novel/)
    "cpu": {
        "n_members": 5,
        "action_frame": "joint_delta",
        "features": "rel_rot6d_fine_fdvel_v1",
        "hidden_dim": 128,
        "n_modes": 5,
        "lr": 1e-3,
        "lr_schedule": "cosine",
        "max_grad_norm": 1.0,
        "epochs": 560,
        "steps_per_epoch": 50,
        "batch_size": 32,
        "subset_fraction": 0.5,
        "strategy": "processes",
        "num_threads": 1,
        "valid_every": 20,
        "snapshot_every": 70,
    },
    # the paper's sizes (for a GPU)
    "paper": {"valid_every": 10},
}


def train_config(preset: str = "quick", **overrides: Any) -> BcRnnTrainConfig:
    """A preset with `overrides` applied (an explicit None sets the field to None), validated."""
    if preset not in PRESETS:
        raise ConfigError(f"unknown preset {preset!r}. Fix: use one of {sorted(PRESETS)}.")
    data = dict(PRESETS[preset])
    data.update(overrides)
    cfg: BcRnnTrainConfig = validate_model(BcRnnTrainConfig, data, source=f"preset {preset!r}")
    return cfg


Precision = Literal["float32", "bfloat16", "int8"]


class BcRnnEnsembleSettings(StrictModel):
    """How to run a trained ensemble: every setting of `BcRnnEnsemble` but the checkpoint.

    Why a model of its own: `BcRnnEnsemble(checkpoint, content_hash, settings)` takes an
    in-memory checkpoint, so its settings are this model; `BcRnnEnsembleConfig` adds the
    checkpoint's path for the registry and `BcRnnEnsemble.load`.
    """

    #: the field that sets the ensemble size M (the pipeline's sweep sets it)
    size_field: ClassVar[str] = "n_members"

    n_members: int | None = Field(
        None,
        ge=1,
        validation_alias=AliasChoices("n_members", "members"),
        description="use the first k members (paper: sizes 1/5/10/15); None: all. "
        "'members', its name before 2026-12, is read as well",
    )
    device: str = Field("auto", description="'auto' (CUDA when present), 'cpu', 'cuda', ...")
    action_mode: ActionMode = Field(
        "best_mode",
        description="'best_mode': mean of the most likely GMM component (robomimic's low-noise "
        "evaluation); 'mixture_mean': the mixture's mean",
    )
    hidden_reset: int | Literal["seq_length", "never"] = Field(
        "seq_length",
        description="restart each env's LSTM state every this many steps; 'seq_length' does as "
        "robomimic's rollouts do (every training sequence length), 'never' carries it forever",
    )
    num_threads: int | None = Field(None, ge=1, description="torch CPU threads (None: leave)")
    gripper_vote_m: float | None = Field(
        None,
        gt=0.0,
        lt=GRIPPER_OPEN_M,
        description="read the gripper as a decision: each member votes 'open' when its width "
        "is above this (m), and with more than half the votes the ensemble commands the open "
        "width, else the mean of the members voting closed; None: the members' mean width. "
        "Where the demos release, the GMM's most likely component carries a width between "
        "the closed and open labels (pick_place: about 0.05 between 0.04 and 0.08), so the "
        "mean never opens the grasp there (docs/results/physics_step/)",
    )
    chunk_decay: float = Field(
        0.01,
        ge=0.0,
        le=1.0,
        description="action chunks (chunk_length > 1): the executed action is the weighted "
        "mean of every prediction made for this step, the one made a steps before weighing "
        "exp(chunk_decay * a), older ones more (ACT's temporal ensembling, w_i = exp(-m i) "
        "with w_0 the oldest and m = 0.01, Zhao et al. 2023); ignored for chunk_length 1",
    )
    precision: Precision = Field(
        "float32",
        description="'float32' (exact: equals each member's own nn.LSTM to 1e-5) or 'bfloat16' "
        "(the LSTM and head weights in bfloat16, accumulation, gates and cell state in float32: "
        "half the memory traffic per step) or 'int8' (the LSTM weights in int8, a scale per "
        "gate row, the rest float32: a quarter of float32's bytes, the fastest at one env); "
        "the variances differ slightly between precisions, so thresholds are bound to one",
    )

    @field_validator("hidden_reset")
    @classmethod
    def _reset_positive(cls, v: int | str) -> int | str:
        if isinstance(v, int) and v < 1:
            raise ValueError(f"hidden_reset={v} must be >= 1, 'seq_length' or 'never'")
        return v

    @field_validator("device")
    @classmethod
    def _device_valid(cls, v: str) -> str:
        return BcRnnTrainConfig._device_valid(v)


class BcRnnEnsembleConfig(BcRnnEnsembleSettings):
    """How to load a trained ensemble as an `UncertaintyEstimator` (``create("estimator",
    "bc-rnn-ensemble", checkpoint=..., n_members=k)``): the checkpoint's path and the
    run-time settings (`BcRnnEnsembleSettings`)."""

    checkpoint: str = Field(description="path of the ensemble checkpoint (.pt)")
