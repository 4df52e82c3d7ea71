"""The three ways to train M members (bench/bench_ensemble.py measures them against each other).

* ``sequential``: member by member, each a fused `nn.LSTM` with its own Adam.
* ``grouped``: all members as stacked parameters (`GroupedNet`), one bmm computation per step.
* ``processes``: members spread over worker processes, each training its share sequentially.

Every strategy gives member m the same initial weights (torch seed of (seed, m)) and the same
batches (numpy generator of (seed, m)), so they train the same ensemble up to float rounding.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from collections.abc import Callable
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from ..workers import process_pool
from .config import BcRnnTrainConfig
from .data import BatchStream, SequenceData, member_torch_seed
from .gmm import gmm_nll, split_head
from .model import GroupedNet, MemberNet, NetShape, stack_members

#: progress callback: (member or -1 for all, gradient steps done, latest loss)
Progress = Callable[[int, int, float], None]


@dataclass
class MemberPlan:
    """What one member trains on."""

    member: int
    windows: np.ndarray  # window indices into the training SequenceData
    rng_state: dict[str, Any]  # numpy bit-generator state for its batch order


@dataclass
class MemberLog:
    """One member's training curve (a row per epoch) and its weights at the snapshot epochs
    (`BcRnnTrainConfig.snapshot_every`; the stacked layout without the member axis, CPU)."""

    member: int
    rows: list[dict[str, float | int | None]] = field(default_factory=list)
    snapshots: dict[int, dict[str, torch.Tensor]] = field(default_factory=dict)


@dataclass
class Job:
    """Everything a strategy needs (picklable, for worker processes)."""

    config: BcRnnTrainConfig
    shape: NetShape
    train: SequenceData
    valid: SequenceData | None
    valid_windows: np.ndarray | None
    plans: list[MemberPlan]
    device: str
    vel_columns: slice | None = None  # joint velocities in the features (vel_input_noise)
    vel_mean_over_std: np.ndarray | None = None  # their normaliser's mean / std (vel_input_scale)


def _masked_nll(raw: torch.Tensor, act: torch.Tensor, mask: torch.Tensor, job: Job) -> torch.Tensor:
    """Mean NLL over the unmasked steps; `raw` `(..., B, L, out)` -> `(...)`."""
    means, std, logits = split_head(
        raw, job.shape.n_modes, job.shape.action_dim, job.config.min_std
    )
    nll = gmm_nll(means, std, logits, act)
    return (nll * mask).sum(dim=(-1, -2)) / mask.sum(dim=(-1, -2)).clamp_min(1.0)


def _batch(data: SequenceData, windows: np.ndarray, job: Job) -> tuple[torch.Tensor, ...]:
    obs, act, mask = data.gather(windows, job.config.seq_length)
    dev = job.device
    return (
        torch.from_numpy(obs).to(dev),
        torch.from_numpy(act).to(dev),
        torch.from_numpy(mask).to(dev),
    )


def _train_batch(data: SequenceData, windows: np.ndarray, job: Job) -> tuple[torch.Tensor, ...]:
    """A training batch, with `vel_input_scale` and `vel_input_noise` on the joint-velocity
    inputs (torch's generator, seeded per member by `_init_member`)."""
    obs, act, mask = _batch(data, windows, job)
    cols, cfg = job.vel_columns, job.config
    if cols is None or (cfg.vel_input_noise <= 0.0 and cfg.vel_input_scale <= 0.0):
        return obs, act, mask
    obs = obs.clone()
    if cfg.vel_input_scale > 0.0 and job.vel_mean_over_std is not None:
        # x = (v - m) / s; the velocity times f is f * x + (f - 1) * m / s in normalised units
        u = torch.rand((*obs.shape[:-2], 1, 1), device=obs.device, dtype=obs.dtype)
        f = torch.exp((2.0 * u - 1.0) * cfg.vel_input_scale)
        offset = torch.as_tensor(job.vel_mean_over_std, device=obs.device, dtype=obs.dtype)
        obs[..., cols] = f * obs[..., cols] + (f - 1.0) * offset
    if cfg.vel_input_noise > 0.0:
        obs[..., cols] += cfg.vel_input_noise * torch.randn_like(obs[..., cols])
    return obs, act, mask


def _steps_per_epoch(job: Job, plan: MemberPlan) -> int:
    if job.config.steps_per_epoch is not None:
        return job.config.steps_per_epoch
    return max(1, int(np.ceil(plan.windows.size / job.config.batch_size)))


def _stream(job: Job, plan: MemberPlan) -> BatchStream:
    rng = np.random.default_rng()
    rng.bit_generator.state = plan.rng_state
    return BatchStream(plan.windows, job.config.batch_size, rng)


def _init_member(job: Job, member: int) -> MemberNet:
    torch.manual_seed(member_torch_seed(job.config.seed, member))
    return MemberNet(job.shape).to(job.device)


def _make_optim(params: Any, cfg: BcRnnTrainConfig) -> torch.optim.Optimizer:
    return torch.optim.Adam(params, lr=cfg.lr, weight_decay=cfg.weight_decay)


def lr_factor(step: int, total: int, cfg: BcRnnTrainConfig) -> float:
    """The learning rate of gradient step `step` (0-based) of `total`, as a fraction of lr."""
    if cfg.lr_schedule == "constant":
        return 1.0
    warm = min(cfg.lr_warmup_steps, max(total - 1, 0))
    if step < warm:
        return (step + 1) / warm
    span = max(total - warm - 1, 1)
    progress = min(max(step - warm, 0) / span, 1.0)
    low = cfg.lr_final_fraction
    return low + (1.0 - low) * 0.5 * (1.0 + float(np.cos(np.pi * progress)))


def _make_schedule(
    opt: torch.optim.Optimizer, cfg: BcRnnTrainConfig, total: int
) -> torch.optim.lr_scheduler.LambdaLR:
    return torch.optim.lr_scheduler.LambdaLR(opt, lambda step: lr_factor(step, total, cfg))


def _valid_loss_sequential(net: MemberNet, job: Job, chunk: int = 512) -> float | None:
    if job.valid is None or job.valid_windows is None or job.valid_windows.size == 0:
        return None
    total, count = 0.0, 0.0
    with torch.no_grad():
        for i in range(0, job.valid_windows.size, chunk):
            obs, act, mask = _batch(job.valid, job.valid_windows[i : i + chunk], job)
            raw, _ = net(obs)
            weight = float(mask.sum())
            total += float(_masked_nll(raw, act, mask, job)) * weight
            count += weight
    return total / max(count, 1.0)


def train_sequential(
    job: Job, progress: Progress | None = None
) -> tuple[dict[str, torch.Tensor], list[MemberLog]]:
    """Member by member with `nn.LSTM`; returns the stacked tensors (CPU) and the logs."""
    nets, logs = [], []
    cfg = job.config
    for plan in job.plans:
        net = _init_member(job, plan.member)
        opt = _make_optim(net.parameters(), cfg)
        sched = _make_schedule(opt, cfg, cfg.epochs * _steps_per_epoch(job, plan))
        stream = _stream(job, plan)
        log = MemberLog(plan.member)
        t0, done = time.perf_counter(), 0
        for epoch in range(1, cfg.epochs + 1):
            losses = []
            for _ in range(_steps_per_epoch(job, plan)):
                obs, act, mask = _train_batch(job.train, stream.next(), job)
                raw, _ = net(obs)
                loss = _masked_nll(raw, act, mask, job)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                if cfg.max_grad_norm is not None:
                    torch.nn.utils.clip_grad_norm_(net.parameters(), cfg.max_grad_norm)
                opt.step()
                sched.step()
                done += 1
                losses.append(float(loss.detach()))
                if progress is not None:
                    progress(plan.member, 1, losses[-1])
            valid = _valid_loss_sequential(net, job) if _validate_now(epoch, cfg) else None
            log.rows.append(_row(epoch, done, losses, valid, t0))
            if _snapshot_now(epoch, cfg):
                log.snapshots[epoch] = {k: v[0].cpu() for k, v in stack_members([net]).items()}
        nets.append(net.cpu())
        logs.append(log)
    return stack_members(nets), logs


def train_grouped(
    job: Job, progress: Progress | None = None
) -> tuple[dict[str, torch.Tensor], list[MemberLog]]:
    """All members in one stacked-weight computation per gradient step."""
    cfg = job.config
    net = GroupedNet([_init_member(job, p.member) for p in job.plans]).to(job.device)
    opt = _make_optim(net.parameters(), cfg)
    streams = [_stream(job, p) for p in job.plans]
    logs = [MemberLog(p.member) for p in job.plans]
    steps = max(_steps_per_epoch(job, p) for p in job.plans)
    sched = _make_schedule(opt, cfg, cfg.epochs * steps)
    t0, done = time.perf_counter(), 0
    for epoch in range(1, cfg.epochs + 1):
        losses: list[np.ndarray] = []
        for _ in range(steps):
            batches = [_train_batch(job.train, s.next(), job) for s in streams]
            obs, act, mask = (torch.stack(parts) for parts in zip(*batches))
            per_member = _masked_nll(net(obs), act, mask, job)  # (M,)
            opt.zero_grad(set_to_none=True)
            per_member.sum().backward()
            if cfg.max_grad_norm is not None:
                _clip_per_member(net, cfg.max_grad_norm)
            opt.step()
            sched.step()
            done += 1
            losses.append(per_member.detach().cpu().numpy())
            if progress is not None:
                progress(-1, len(job.plans), float(losses[-1].mean()))
        valid = _valid_loss_grouped(net, job) if _validate_now(epoch, cfg) else None
        stacked = np.stack(losses)
        snap = net.tensors() if _snapshot_now(epoch, cfg) else None
        for i, log in enumerate(logs):
            v = None if valid is None else float(valid[i])
            log.rows.append(_row(epoch, done, list(stacked[:, i]), v, t0))
            if snap is not None:
                log.snapshots[epoch] = {k: t[i].cpu().clone() for k, t in snap.items()}
    return {k: v.cpu() for k, v in net.tensors().items()}, logs


def _clip_per_member(net: GroupedNet, max_norm: float) -> None:
    """Clip each member's gradient norm separately (as its own optimiser would)."""
    grads = [p.grad for p in net.parameters() if p.grad is not None]
    sq = torch.stack([g.reshape(g.shape[0], -1).pow(2).sum(dim=1) for g in grads]).sum(dim=0)
    scale = (max_norm / (torch.sqrt(sq) + 1e-6)).clamp(max=1.0)  # (M,)
    for g in grads:
        g.mul_(scale.reshape(-1, *([1] * (g.dim() - 1))))


def _valid_loss_grouped(net: GroupedNet, job: Job, chunk: int = 512) -> np.ndarray | None:
    if job.valid is None or job.valid_windows is None or job.valid_windows.size == 0:
        return None
    m = len(job.plans)
    total, count = np.zeros(m), 0.0
    with torch.no_grad():
        for i in range(0, job.valid_windows.size, chunk):
            obs, act, mask = _batch(job.valid, job.valid_windows[i : i + chunk], job)
            raw = net(obs.unsqueeze(0).expand(m, *obs.shape))
            per = _masked_nll(raw, act, mask, job)  # broadcasts over members: (M,)
            weight = float(mask.sum())
            total += per.cpu().numpy() * weight
            count += weight
    return total / max(count, 1.0)


def _validate_now(epoch: int, cfg: BcRnnTrainConfig) -> bool:
    """Every `valid_every` epochs, and always after the last."""
    return epoch % cfg.valid_every == 0 or epoch == cfg.epochs


def _snapshot_now(epoch: int, cfg: BcRnnTrainConfig) -> bool:
    """Every `snapshot_every` epochs before the last (the last is the checkpoint itself)."""
    every = cfg.snapshot_every
    return every is not None and epoch % every == 0 and epoch < cfg.epochs


def _row(
    epoch: int, steps: int, losses: list[float], valid: float | None, t0: float
) -> dict[str, float | int | None]:
    return {
        "epoch": epoch,
        "steps": steps,
        "train_nll": float(np.mean(losses)) if losses else float("nan"),
        "valid_nll": valid,
        "elapsed_s": round(time.perf_counter() - t0, 3),
    }


# ---------------------------------------------------------------------- worker processes


#: a worker sends its progress at most this often (seconds): one message a gradient step went
#: through the manager's queue at about 200 a second with the quick preset's small steps, and
#: the parent and the manager spent about a fifth of a core relaying them
PROGRESS_EVERY_S = 0.25


class _Batched:
    """A worker's `Progress` that sums the steps per member and sends them at most every
    `PROGRESS_EVERY_S` (each with the member's latest loss), and on `flush`."""

    def __init__(self, queue: Any) -> None:
        self.queue = queue
        self.pending: dict[int, tuple[int, float]] = {}
        self.sent = time.perf_counter()

    def __call__(self, member: int, n: int, loss: float) -> None:
        steps = self.pending.get(member, (0, loss))[0]
        self.pending[member] = (steps + n, loss)
        if time.perf_counter() - self.sent >= PROGRESS_EVERY_S:
            self.flush()

    def flush(self) -> None:
        for member, (steps, loss) in self.pending.items():
            self.queue.put((member, steps, loss))
        self.pending.clear()
        self.sent = time.perf_counter()


def _worker(job: Job, threads: int, queue: Any) -> tuple[dict[str, np.ndarray], list[MemberLog]]:
    torch.set_num_threads(threads)
    report = _Batched(queue)
    tensors, logs = train_sequential(job, report)
    report.flush()
    for log in logs:  # numpy across the process boundary, as the final weights
        log.snapshots = {e: {k: v.numpy() for k, v in t.items()} for e, t in log.snapshots.items()}  # type: ignore[misc]
    return {k: v.numpy() for k, v in tensors.items()}, logs


def train_processes(
    job: Job, progress: Progress | None = None, n_workers: int | None = None
) -> tuple[dict[str, torch.Tensor], list[MemberLog]]:
    """Members spread round-robin over worker processes (spawned), each with its share of the
    CPU threads; the per-member results are re-stacked in member order. `n_workers` None:
    `balanced_workers` for the machine's cores."""
    cores = os.cpu_count() or 1
    workers = max(1, min(n_workers or balanced_workers(len(job.plans), cores), len(job.plans)))
    threads = worker_threads(cores, workers, job.config.num_threads)
    shares = [job.plans[i::workers] for i in range(workers)]
    ctx = mp.get_context("spawn")
    with ctx.Manager() as manager:
        queue = manager.Queue()
        # the SDK's one pool (`safechem_core.workers`): a worker killed mid-training (e.g. out
        # of memory) fails the run with BrokenProcessPool instead of hanging it
        with process_pool(workers) as pool:
            futures = [
                pool.submit(_worker, _sub_job(job, share), threads, queue) for share in shares
            ]
            while not all(f.done() for f in futures):
                _drain(queue, progress, timeout=0.2)
            _drain(queue, progress, timeout=0.0)
            try:
                results = [f.result() for f in futures]
            except BrokenProcessPool as exc:
                raise RuntimeError(
                    f"a training worker process died ({exc}); it may have run out of memory. "
                    "Fix: use fewer workers (n_workers) or strategy='sequential'."
                ) from exc
    by_member: dict[int, tuple[dict[str, np.ndarray], int, MemberLog]] = {}
    for share, (tensors, logs) in zip(shares, results):
        for j, (plan, log) in enumerate(zip(share, logs)):
            log.snapshots = {  # back from numpy (`_worker`)
                e: {k: torch.from_numpy(np.asarray(v)) for k, v in t.items()}
                for e, t in log.snapshots.items()
            }
            by_member[plan.member] = (tensors, j, log)
    order = [p.member for p in job.plans]
    names = list(results[0][0])
    stacked = {
        name: torch.from_numpy(np.stack([by_member[m][0][name][by_member[m][1]] for m in order]))
        for name in names
    }
    return stacked, [by_member[m][2] for m in order]


def worker_threads(cores: int, workers: int, num_threads: int | None) -> int:
    """Torch threads a training worker gets: its share of the cores, at most `num_threads`
    (the config's cap; the CPU presets pin 1, and one worker on 2 cores then runs 1 thread,
    not 2 that fight whatever else runs there)."""
    share = max(1, cores // max(1, workers))
    return share if num_threads is None else max(1, min(share, num_threads))


def balanced_workers(members: int, cores: int) -> int:
    """The fewest worker processes that finish `members` equal trainings soonest on `cores`.

    A worker trains its members one after another, and workers beyond the core count share
    the cores. So the wall time is ceil(members / w) * max(1, w / cores) member-trainings.
    With 5 members on 2 cores, 2 workers take 3 units (one idles for the last), 5 take 2.5.
    """
    if members <= 1 or cores <= 1:
        return 1
    best, best_wall = members, float("inf")
    for w in range(min(cores, members), members + 1):
        wall = -(-members // w) * max(1.0, w / cores)
        if wall < best_wall - 1e-9:
            best, best_wall = w, wall
    return best


def _sub_job(job: Job, plans: list[MemberPlan]) -> Job:
    return Job(
        job.config, job.shape, job.train, job.valid, job.valid_windows, plans, "cpu",
        job.vel_columns,
    )  # fmt: skip


def _drain(queue: Any, progress: Progress | None, timeout: float) -> None:
    import queue as queue_mod

    while True:
        try:
            item = queue.get(timeout=timeout) if timeout > 0 else queue.get_nowait()
        except queue_mod.Empty:
            return
        if progress is not None:
            progress(*item)
        timeout = 0.0
