"""Benchmark the BC-RNN ensemble: one control step (batched vs a loop over member models) and
training throughput of each strategy (sequential nn.LSTM, grouped bmm, worker processes).

    python bench/bench_ensemble.py                   # everything, paper-size inference
    python bench/bench_ensemble.py --skip-train      # inference only
    python bench/bench_ensemble.py --train-hidden 400 --train-steps 2
    python bench/bench_ensemble.py --skip-train --torch-only   # without the compiled kernels

The machine is shared: the load average is printed with every section; timings are medians.
Prints side-by-side ratios; asserts nothing.
"""

from __future__ import annotations

import argparse
import functools
import os
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from safechem_core.datasets import Episode
from safechem_core.ensemble import native
from safechem_core.ensemble.checkpoint import EnsembleCheckpoint
from safechem_core.ensemble.config import train_config
from safechem_core.ensemble.data import Normaliser, SequenceData
from safechem_core.ensemble.estimator import BcRnnEnsemble
from safechem_core.ensemble.gmm import best_mode_action, split_head
from safechem_core.ensemble.model import MemberNet, NetShape, stack_members
from safechem_core.ensemble.strategies import (
    Job,
    MemberPlan,
    train_grouped,
    train_processes,
    train_sequential,
)


def load() -> str:
    one, five, _ = os.getloadavg()
    return f"load avg {one:.2f} (1 min) {five:.2f} (5 min) on {os.cpu_count()} cores"


def _median_ms(fn: Callable[[], object], repeats: int, warmup: int = 3) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


# ---------------------------------------------------------------------- inference


def make_ensemble(
    m: int, hidden: int, layers: int, modes: int
) -> tuple[EnsembleCheckpoint, list[MemberNet]]:
    shape = NetShape(29, 8, hidden, layers, modes)
    torch.manual_seed(0)
    members = [MemberNet(shape).eval() for _ in range(m)]
    tensors = stack_members(members)
    tensors.update(
        obs_mean=torch.zeros(29),
        obs_std=torch.ones(29),
        act_mean=torch.zeros(8),
        act_std=torch.ones(8),
    )
    cfg = train_config("paper", n_members=m, hidden_dim=hidden, n_layers=layers, n_modes=modes)
    meta = {"obs_dim": 29, "action_dim": 8, "n_members": m}
    return EnsembleCheckpoint(cfg, tensors, meta), members


class MemberLoop:
    """The baseline: every member its own nn.LSTM model, called one after the other."""

    def __init__(self, members: list[MemberNet], ckpt: EnsembleCheckpoint, n_envs: int) -> None:
        self.members = members
        self.shape = ckpt.shape
        self.t = ckpt.tensors
        self.state: list = [None] * len(members)
        self.min_std = ckpt.config.min_std

    @torch.inference_mode()
    def predict(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = (torch.as_tensor(obs, dtype=torch.float32) - self.t["obs_mean"]) / self.t["obs_std"]
        actions = []
        for i, net in enumerate(self.members):
            raw, self.state[i] = net(x[:, None], self.state[i])
            means, _, logits = split_head(raw[:, 0], self.shape.n_modes, 8, self.min_std)
            a = best_mode_action(means, logits) * self.t["act_std"] + self.t["act_mean"]
            actions.append(a.numpy().astype(np.float64))
        stacked = np.stack(actions)
        return stacked.mean(axis=0), stacked.var(axis=0)


def weight_read_floor_ms(n_bytes: int, repeats: int) -> float:
    """The time to read `n_bytes` once (a sum over a buffer of that size, not cache-warm for
    the next repeat only when it exceeds the caches): a step cannot be faster at n_envs = 1,
    where every weight is read once per step and used for one multiply-add."""
    buf = torch.ones(n_bytes // 4)
    return _median_ms(buf.sum, repeats)


def bench_inference(args: argparse.Namespace) -> None:
    m, h = args.members, args.hidden
    print(f"\n== one control step: M={m}, {args.layers}x{h} LSTM, {args.modes} modes ({load()})")
    if args.torch_only:
        native.NATIVE = None  # the estimator's torch paths, as on an install without a compiler
    print(f"  compiled kernels: {native.kernel() or 'not used (torch ops instead)'}")
    ckpt, members = make_ensemble(m, h, args.layers, args.modes)
    n_weights = sum(t.numel() for k, t in ckpt.tensors.items() if k[0] == "w")
    for threads in args.threads:
        torch.set_num_threads(threads)
        floors = {p: weight_read_floor_ms(n_weights * b, args.repeats) for p, b in BYTES.items()}
        print(
            f"  threads={threads}: reading the LSTM weights once ({n_weights / 1e6:.1f} M) takes "
            + ", ".join(
                f"{floors[p]:.2f} ms in {p} ({n_weights * BYTES[p] / 1e6:.0f} MB)" for p in BYTES
            )
        )
        for n_envs in (1, 100):
            rng = np.random.default_rng(0)
            obs = rng.normal(size=(n_envs, 29))
            loop = MemberLoop(members, ckpt, n_envs)
            reps = args.repeats if n_envs == 1 else max(5, args.repeats // 4)
            t_loop = _median_ms(functools.partial(loop.predict, obs), reps)
            row = f"  threads={threads} n_envs={n_envs:3d}: member loop {t_loop:7.2f} ms"
            for precision in BYTES:
                est = BcRnnEnsemble(
                    ckpt, "bench", device="cpu", hidden_reset="never", precision=precision
                )
                est.reset(n_envs)
                t = _median_ms(functools.partial(est.predict, obs), reps)
                row += f" | batched {precision} {t:7.2f} ms ({t_loop / t:4.1f}x loop"
                row += f", {t / floors[precision]:.2f}x floor)" if n_envs == 1 else ")"
            print(f"{row} | {load()}")


BYTES = {"float32": 4, "bfloat16": 2, "int8": 1}  # bytes per LSTM weight in each precision


# ---------------------------------------------------------------------- training


def make_job(m: int, args: argparse.Namespace, steps: int) -> Job:
    cfg = train_config(
        "paper",
        n_members=m,
        hidden_dim=args.train_hidden,
        n_modes=args.modes,
        epochs=1,
        steps_per_epoch=steps,
        batch_size=args.batch,
        seq_length=args.seq,
    )
    rng = np.random.default_rng(0)
    eps = [
        Episode(f"demo_{i}", rng.normal(size=(50, 29)), rng.normal(size=(50, 8))) for i in range(40)
    ]
    norm = Normaliser.fit(eps, 1e-3)
    data = SequenceData.build(eps, norm)
    plans = [
        MemberPlan(
            i, np.arange(data.n_windows), dict(np.random.default_rng([0, i]).bit_generator.state)
        )
        for i in range(m)
    ]
    shape = NetShape(29, 8, args.train_hidden, 2, args.modes)
    return Job(cfg, shape, data, None, None, plans, "cpu")


def bench_training(args: argparse.Namespace) -> None:
    print(
        f"\n== training throughput: {2}x{args.train_hidden} LSTM, {args.modes} modes, batch "
        f"{args.batch} x seq {args.seq} per member, {args.train_steps} steps per member, "
        f"{args.train_threads} thread(s) in-process, 1 per worker "
        f"({load()})"
    )
    torch.set_num_threads(args.train_threads)
    for m in args.train_members:
        samples = m * args.train_steps * args.batch * args.seq
        rows = {}
        train_sequential(make_job(1, args, 1))  # warm the oneDNN primitives
        t0 = time.perf_counter()
        train_sequential(make_job(m, args, args.train_steps))
        rows["sequential (nn.LSTM, member by member)"] = time.perf_counter() - t0
        train_grouped(make_job(m, args, 1))
        t0 = time.perf_counter()
        train_grouped(make_job(m, args, args.train_steps))
        rows["grouped (stacked weights, bmm)"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        _, logs = train_processes(make_job(m, args, args.train_steps), n_workers=args.workers)
        wall = time.perf_counter() - t0
        # steady state: the busiest worker's summed training time (spawn and import excluded)
        workers = args.workers or os.cpu_count() or 1
        busy = max(
            sum(log.rows[-1]["elapsed_s"] for log in logs[w::workers])  # type: ignore[misc]
            for w in range(min(workers, m))
        )
        rows[f"processes ({workers} workers, wall incl. spawn)"] = wall
        rows[f"processes ({workers} workers, steady state)"] = float(busy)
        base = rows["sequential (nn.LSTM, member by member)"]
        print(f"  M={m}: {samples} timestep-samples ({load()})")
        for name, seconds in rows.items():
            print(
                f"    {name:45s} {samples / seconds:10.0f} samples/s  {seconds:7.2f} s  "
                f"{base / seconds:5.2f}x sequential"
            )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--members", type=int, default=15)
    p.add_argument("--hidden", type=int, default=400)
    p.add_argument("--layers", type=int, default=2)
    p.add_argument("--modes", type=int, default=10)
    p.add_argument("--repeats", type=int, default=40)
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    p.add_argument("--skip-train", action="store_true")
    p.add_argument("--skip-inference", action="store_true")
    p.add_argument(
        "--torch-only", action="store_true", help="leave the compiled kernels out (setup.py)"
    )
    p.add_argument("--train-members", type=int, nargs="+", default=[5, 15])
    p.add_argument("--train-hidden", type=int, default=128, help="the cpu preset's size")
    p.add_argument("--train-steps", type=int, default=6)
    p.add_argument("--batch", type=int, default=100)
    p.add_argument("--seq", type=int, default=16)
    p.add_argument("--workers", type=int, default=None)
    p.add_argument(
        "--train-threads", type=int, default=1, help="torch threads of the in-process strategies"
    )
    args = p.parse_args()
    print(f"torch {torch.__version__}, {load()}")
    if not args.skip_inference:
        bench_inference(args)
    if not args.skip_train:
        bench_training(args)


if __name__ == "__main__":
    main()
