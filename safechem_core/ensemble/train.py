"""Training an ensemble from a robomimic-layout dataset and writing its checkpoint and logs.

``train_ensemble(dataset, config, out)`` is what ``safechem-shield train`` calls.
"""

from __future__ import annotations

import csv
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..atomic import atomic_open, write_json
from ..datasets.robomimic import Episode, RobomimicDataset, check_finite, read_robomimic
from ..errors import ConfigError, DatasetError
from ._device import resolve_device
from .checkpoint import EnsembleCheckpoint
from .config import BcRnnTrainConfig
from .data import (
    Normaliser,
    SequenceData,
    arrays_sha256,
    learning_view,
    member_rng,
    member_subset,
    velocity_gain,
)
from .features import velocity_columns
from .model import NetShape
from .strategies import (
    Job,
    MemberLog,
    MemberPlan,
    Progress,
    train_grouped,
    train_processes,
    train_sequential,
)


@dataclass(frozen=True)
class TrainResult:
    """What `train_ensemble` produced."""

    checkpoint: Path
    content_hash: str
    strategy: str
    device: str
    seconds: float
    log_dir: Path
    logs: list[MemberLog] = field(default_factory=list)
    #: the snapshot checkpoints (`BcRnnTrainConfig.snapshot_every`), oldest first
    snapshots: list[Path] = field(default_factory=list)

    def final(self) -> list[dict[str, Any]]:
        """Per member, the last epoch's row of its log."""
        return [log.rows[-1] for log in self.logs if log.rows]


def choose_strategy(config: BcRnnTrainConfig, device: torch.device) -> str:
    """The strategy for ``strategy="auto"``.

    Measured by bench/bench_ensemble.py on the 2-core machine (2x128 LSTM, batch 100 x 16):
    member by member with the fused `nn.LSTM` 86k timestep-samples/s at 2 threads (50-56k at
    one), the grouped bmm form 2.6-3x slower, two single-thread worker processes 1.1x faster in
    steady state when the machine is idle and 0.6-1.0x when its cores are shared, and they pay
    seconds of start-up and twice the memory: so CPU -> ``sequential``. On CUDA (not measured
    here: no GPU) the grouped form is the choice: one kernel per step for all members instead
    of M small ones.
    """
    if config.strategy != "auto":
        return config.strategy
    return "grouped" if device.type == "cuda" else "sequential"


def _split(ds: RobomimicDataset, config: BcRnnTrainConfig) -> tuple[list[Episode], list[Episode]]:
    if config.train_filter_key is not None and config.train_filter_key in ds.masks:
        train = ds.split(config.train_filter_key)
    else:
        valid_names = (
            set(ds.masks.get(config.valid_filter_key, [])) if config.valid_filter_key else set()
        )
        train = [ep for ep in ds.episodes if ep.name not in valid_names]
    valid = (
        ds.split(config.valid_filter_key)
        if config.valid_filter_key is not None and config.valid_filter_key in ds.masks
        else []
    )
    if not train:
        raise DatasetError(
            f"{ds.path}: no training demos (mask/{config.train_filter_key} is empty). Fix: "
            "write a non-empty train mask or set train_filter_key=None."
        )
    return train, valid


def plan_members(
    n_train: int, train: SequenceData, config: BcRnnTrainConfig
) -> tuple[list[MemberPlan], list[np.ndarray]]:
    """Each member's demo subset (indices into the train demos) and batch-order generator."""
    plans, subsets = [], []
    for m in range(config.n_members):
        rng = member_rng(config.seed, m)
        subset = member_subset(n_train, config.subset_fraction, rng)
        windows = train.windows_of(subset)
        plans.append(MemberPlan(m, windows, dict(rng.bit_generator.state)))
        subsets.append(subset)
    return plans, subsets


def train_ensemble(
    dataset: str | os.PathLike[str] | RobomimicDataset,
    config: BcRnnTrainConfig,
    out: str | os.PathLike[str],
    *,
    progress: bool | Callable[[int, int, float], None] = False,
) -> TrainResult:
    """Train `config.n_members` members and write the checkpoint `out` plus training logs.

    Args:
        dataset: a robomimic-layout file (read with `config.obs_keys`) or one already read.
        config: the training config (see `safechem_core.ensemble.config.train_config`).
        out: the checkpoint path (``.pt``); the logs go to ``<out stem>.logs/`` beside it:
            ``member_<m>.csv`` (epoch, steps, train_nll, valid_nll, elapsed_s) and
            ``summary.json``.
        progress: True for a tqdm bar with the loss, or a callback (member, steps, loss).

    Returns:
        A `TrainResult` with the checkpoint's content hash.
    """
    t_start = time.perf_counter()
    ds = (
        dataset
        if isinstance(dataset, RobomimicDataset)
        else read_robomimic(dataset, config.obs_keys)  # checks finiteness as it reads
    )
    if isinstance(dataset, RobomimicDataset):
        check_finite(ds)  # NaN / inf would train NaN weights without a word
    train_eps, valid_eps = _split(ds, config)
    device = resolve_device(config.device)
    strategy = choose_strategy(config, device)
    if strategy == "processes" and device.type != "cpu":
        raise ConfigError(
            f"strategy='processes' trains on CPU workers but device={config.device!r} resolved "
            f"to {device}. Fix: use strategy='grouped' or 'sequential' on a GPU, or device='cpu'."
        )
    threads_before = torch.get_num_threads()
    if config.num_threads is not None:
        torch.set_num_threads(config.num_threads)
    job, norm, gain, subsets = _prepare(train_eps, valid_eps, config, str(device))
    callback, bar = _progress(progress, config, job.plans, job)
    try:
        if strategy == "sequential":
            tensors, logs = train_sequential(job, callback)
        elif strategy == "grouped":
            tensors, logs = train_grouped(job, callback)
        else:
            tensors, logs = train_processes(job, callback, config.n_workers)
    finally:
        torch.set_num_threads(threads_before)
        if bar is not None:
            bar.close()
    tensors = _with_normaliser(tensors, norm, gain)
    seconds = time.perf_counter() - t_start
    meta = {
        "obs_dim": job.shape.obs_dim,
        "raw_obs_dim": int(train_eps[0].obs.shape[1]),
        "action_dim": job.shape.action_dim,
        "n_members": config.n_members,
        "dataset": _dataset_meta(ds, train_eps, valid_eps),
        "member_demos": [[train_eps[i].name for i in s] for s in subsets],
        "final": [log.rows[-1] if log.rows else None for log in logs],
        "strategy": strategy,
        "device": str(device),
        "train_seconds": round(seconds, 3),
        "torch_version": torch.__version__,
    }
    ckpt = EnsembleCheckpoint(config=config, tensors=tensors, meta=meta)
    digest = ckpt.save(out)
    snapshots = write_snapshots(out, logs, config, meta, (norm, gain))
    log_dir = write_logs(out, logs, meta, digest)
    return TrainResult(Path(out), digest, strategy, str(device), seconds, log_dir, logs, snapshots)


def _prepare(
    train_eps: list[Episode], valid_eps: list[Episode], config: BcRnnTrainConfig, device: str
) -> tuple[Job, Normaliser, np.ndarray | None, list[np.ndarray]]:
    """The training job (what the members learn from, normalised, their plans and the
    network's shape), the normaliser, the joint_delta_vel gain and the members' subsets."""
    gain = (
        config.vel_gain_scale * velocity_gain(train_eps)
        if config.action_frame == "joint_delta_vel"
        else None
    )
    frame, feats = config.action_frame, config.features
    chunk = config.chunk_length
    learn_train = learning_view(train_eps, frame, feats, gain, chunk)
    learn_valid = learning_view(valid_eps, frame, feats, gain, chunk)
    norm = Normaliser.fit(learn_train, config.std_floor)
    train_data = SequenceData.build(learn_train, norm)
    valid_data = SequenceData.build(learn_valid, norm) if learn_valid else None
    valid_windows = None
    if valid_data is not None:
        rng = np.random.default_rng([config.seed, 10_007])
        n = min(config.valid_max_windows, valid_data.n_windows)
        valid_windows = np.sort(rng.choice(valid_data.n_windows, size=n, replace=False))
    plans, subsets = plan_members(len(train_eps), train_data, config)
    shape = NetShape(
        obs_dim=train_data.obs.shape[1],
        action_dim=train_data.act.shape[1],
        hidden_dim=config.hidden_dim,
        n_layers=config.n_layers,
        n_modes=config.n_modes,
    )
    vel_cols = velocity_columns(config.features, int(train_eps[0].obs.shape[1]))
    vel_offset = None if vel_cols is None else norm.obs_mean[vel_cols] / norm.obs_std[vel_cols]
    job = Job(
        config, shape, train_data, valid_data, valid_windows, plans, device, vel_cols, vel_offset
    )
    return job, norm, gain, subsets


def _with_normaliser(
    tensors: dict[str, torch.Tensor], norm: Normaliser, gain: np.ndarray | None
) -> dict[str, torch.Tensor]:
    """The members' stacked weights plus the normaliser (and gain), float32 on the CPU."""
    for name, value in (
        ("obs_mean", norm.obs_mean),
        ("obs_std", norm.obs_std),
        ("act_mean", norm.act_mean),
        ("act_std", norm.act_std),
    ):
        tensors[name] = torch.as_tensor(value, dtype=torch.float32)
    if gain is not None:
        tensors["act_vel_gain"] = torch.as_tensor(gain, dtype=torch.float32)
    return {k: v.detach().cpu().float().contiguous() for k, v in tensors.items()}


def _dataset_meta(
    ds: RobomimicDataset, train_eps: list[Episode], valid_eps: list[Episode]
) -> dict[str, Any]:
    """What the checkpoint records of the demos it learned from."""
    return {
        "path": str(Path(ds.path).resolve()),
        "sha256": ds.sha256 or None,
        "arrays_sha256": arrays_sha256(train_eps),
        "n_demos": len(ds.episodes),
        "n_train": len(train_eps),
        "n_valid": len(valid_eps),
        "env_args": ds.env_args,
    }


def snapshot_dir_for(out: str | os.PathLike[str]) -> Path:
    """``ENSEMBLE.pt`` -> ``ENSEMBLE.snapshots/`` beside it."""
    p = Path(out)
    return p.with_name(p.stem + ".snapshots")


def write_snapshots(
    out: str | os.PathLike[str],
    logs: list[MemberLog],
    config: BcRnnTrainConfig,
    meta: dict[str, Any],
    normaliser: tuple[Normaliser, np.ndarray | None],
) -> list[Path]:
    """One checkpoint per snapshot epoch, ``<stem>.snapshots/epoch_NNNN.pt``, each a complete
    ensemble (every member at that epoch, the same normaliser) that loads like the final one;
    snapshot files of an earlier training into the same directory are removed. Returns the
    paths, oldest first, and frees the members' copies."""
    directory = snapshot_dir_for(out)
    epochs = sorted(set.intersection(*(set(log.snapshots) for log in logs))) if logs else []
    for stale in directory.glob("epoch_*.pt") if directory.is_dir() else ():
        stale.unlink()
    paths = []
    for epoch in epochs:
        stacked = {
            k: torch.stack([log.snapshots[epoch][k] for log in logs])
            for k in logs[0].snapshots[epoch]
        }
        rows = [next(r for r in log.rows if r["epoch"] == epoch) for log in logs]
        snap_meta = {**meta, "final": rows, "snapshot_epoch": epoch}
        path = directory / f"epoch_{epoch:04d}.pt"
        EnsembleCheckpoint(config, _with_normaliser(stacked, *normaliser), snap_meta).save(path)
        paths.append(path)
    for log in logs:
        log.snapshots = {}
    return paths


def log_dir_for(out: str | os.PathLike[str]) -> Path:
    """``ENSEMBLE.pt`` -> ``ENSEMBLE.logs/`` beside it."""
    p = Path(out)
    return p.with_name(p.stem + ".logs")


def write_logs(
    out: str | os.PathLike[str], logs: list[MemberLog], meta: dict[str, Any], digest: str
) -> Path:
    """One CSV per member and a JSON summary, atomically."""
    directory = log_dir_for(out)
    columns = ["epoch", "steps", "train_nll", "valid_nll", "elapsed_s"]
    for log in logs:
        with atomic_open(directory / f"member_{log.member:02d}.csv", "w") as fh:
            writer = csv.DictWriter(fh, fieldnames=columns)
            writer.writeheader()
            for row in log.rows:
                writer.writerow({k: ("" if row.get(k) is None else row[k]) for k in columns})
    summary = {
        "checkpoint": str(out),
        "content_hash": digest,
        "final": meta["final"],
        "dataset": meta["dataset"],
        "strategy": meta["strategy"],
        "device": meta["device"],
        "train_seconds": meta["train_seconds"],
    }
    write_json(directory / "summary.json", summary)
    return directory


def _progress(
    progress: bool | Callable[[int, int, float], None],
    config: BcRnnTrainConfig,
    plans: list[MemberPlan],
    job: Job,
) -> tuple[Progress | None, Any]:
    if callable(progress):
        return progress, None
    if not progress:
        return None, None
    from tqdm.auto import tqdm

    per_member = [
        config.steps_per_epoch or max(1, int(np.ceil(p.windows.size / config.batch_size)))
        for p in plans
    ]
    total = config.epochs * sum(per_member)
    bar = tqdm(total=total, unit="step", desc=f"train {config.n_members} members", smoothing=0.1)
    state = {"n": 0}

    def update(member: int, n: int, loss: float) -> None:
        bar.update(n)
        state["n"] += n
        if state["n"] % 10 < n or n > 1:
            label = "all" if member < 0 else str(member)
            bar.set_postfix(member=label, nll=f"{loss:.3f}", refresh=False)

    return update, bar
