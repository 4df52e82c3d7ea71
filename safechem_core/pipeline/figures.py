"""The pipeline's figures as PNG files (matplotlib imported lazily, Agg backend)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from ..atomic import atomic_path
from ..errors import require
from ..schemas import Thresholds


def _plt() -> Any:
    mpl = require("matplotlib", "plot")
    mpl.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _log_axis(axis: Any) -> None:
    """A log-scaled axis with at most 6 labelled decades and no minor ticks: a variance that
    spans tens of decades (a toy's, an untrained member's) would otherwise get hundreds of
    tick labels, and laying them out was most of the pipeline's figure time."""
    from matplotlib.ticker import LogLocator, NullLocator

    axis.set_major_locator(LogLocator(numticks=6))
    axis.set_minor_locator(NullLocator())


def _save(fig: Any, path: str | os.PathLike[str]) -> Path:
    with atomic_path(path) as tmp:
        # fixed metadata so the same data give the same bytes
        fig.savefig(tmp, format="png", dpi=90, metadata={"Software": None})
    _plt().close(fig)
    return Path(path)


def density_figure(
    rollouts: Any,
    thresholds: Thresholds,
    components: list[int],
    path: str | os.PathLike[str],
    nominal_label: str = "success",
) -> Path:
    """Success vs failure densities of sigma2 per component with the thresholds (paper Fig. 4).

    `nominal_label` names the successful group (e.g. "success + demos" when the thresholds
    were fitted on demonstrations)."""
    plt = _plt()
    n = len(components)
    cols = min(4, n)
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.4 * rows), squeeze=False)
    ok = [s for s, good in zip(rollouts.sigma2, rollouts.success) if good]
    bad = [s for s, good in zip(rollouts.sigma2, rollouts.success) if not good]
    for ax, (i, c) in zip(axes.flat, enumerate(components)):
        series = []
        for label, group, color in ((nominal_label, ok, "tab:blue"), ("failure", bad, "tab:red")):
            v = np.concatenate([s[:, c] for s in group]) if group else np.zeros(0)
            v = v[v > 0]
            series.append((label, v, color))
        allv = np.concatenate([v for _, v, _ in series])
        if allv.size:
            lo, hi = np.log10(allv.min()), np.log10(allv.max())
            bins = np.logspace(lo, hi + 1e-9, 40)
            for label, v, color in series:
                if v.size:  # one filled step outline a group, not a patch a bar (fast to draw)
                    density, _ = np.histogram(v, bins=bins, density=True)
                    ax.stairs(density, bins, fill=True, alpha=0.5, color=color, label=label)
            ax.set_xscale("log")
            _log_axis(ax.xaxis)
        for q, style in zip(thresholds.quantiles, ("-", "--", ":")):
            ax.axvline(thresholds.theta_for(q)[i], color="k", ls=style, lw=1, label=f"θ{q:.2f}")
        ax.set_title(f"component {c}", fontsize=9)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=6)
    fig.suptitle(f"ensemble variance: {nominal_label} vs failure, with θq", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def sweep_figure(rows: list[Any], task: str, simulator: str, path: str | os.PathLike[str]) -> Path:
    """Success and violation rate vs quantile, one line per ensemble size."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(8, 3))
    mine = [r for r in rows if r.task == task and r.simulator == simulator]
    sizes = sorted({r.size for r in mine if r.size is not None})
    labels = [
        "none",
        *sorted({str(r.quantile) for r in mine if r.quantile not in (None, "none")}),
    ]
    for ax, metric, title in (
        (axes[0], "success_rate", "success"),
        (axes[1], "violation_rate", "safety violations"),
    ):
        for k in sizes:
            by = {str(r.quantile): getattr(r, metric) for r in mine if r.size == k}
            x = [i for i, lab in enumerate(labels) if lab in by and by[lab].mean is not None]
            y = [by[labels[i]].mean for i in x]
            e = [by[labels[i]].sd or 0.0 for i in x]
            ax.errorbar(x, y, yerr=e, marker="o", capsize=3, label=f"M={k}")
        base = [r for r in mine if r.mode == "backup"]
        if base and getattr(base[0], metric).mean is not None:
            ax.axhline(getattr(base[0], metric).mean, color="gray", ls="--", label="backup only")
        ax.set_xticks(range(len(labels)))
        ax.set_xticklabels(["none" if lab == "none" else f"θ{float(lab):.2f}" for lab in labels])
        ax.set_ylim(-0.05, 1.05)
        ax.set_title(f"{title} ({simulator}, {task})", fontsize=9)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def trace_figure(traces: list[dict[str, Any]], title: str, path: str | os.PathLike[str]) -> Path:
    """sigma2 over time for a few episodes, with the switch step marked."""
    plt = _plt()
    n = max(1, len(traces))
    fig, axes = plt.subplots(1, n, figsize=(3.2 * n, 2.6), squeeze=False)
    for ax, tr in zip(axes.flat, traces):
        s = np.asarray(tr["sigma2"], dtype=np.float64)
        if s.size:
            for c in range(min(7, s.shape[1])):
                ax.plot(np.maximum(s[:, c], 1e-12), lw=0.8)
            ax.set_yscale("log")
            _log_axis(ax.yaxis)
        if tr.get("switch_step", -1) >= 0:
            ax.axvline(tr["switch_step"], color="r", lw=1.2, label="switch")
            ax.legend(fontsize=6)
        outcome = "success" if tr.get("success") else (tr.get("violation_kind") or "failure")
        ax.set_title(f"seed {tr['seed']}: {outcome}", fontsize=8)
        ax.set_xlabel("step", fontsize=7)
        ax.tick_params(labelsize=7)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return _save(fig, path)


def training_curves_figure(
    logs_dir: str | os.PathLike[str], path: str | os.PathLike[str]
) -> Path | None:
    """Train and validation NLL per member against gradient steps, from `member_*.csv` logs."""
    from .training_logs import read_member_logs

    logs = read_member_logs(logs_dir)
    if not logs:
        return None
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 3.4))
    for i, log in enumerate(logs):
        for col, style in (("train_nll", "-"), ("valid_nll", "--.")):
            # validation is logged every few epochs: join its points, skip the empty rows
            vals = np.asarray(log.scalars.get(col, []), dtype=float)
            keep = np.isfinite(vals)
            if keep.any():
                steps = np.asarray(log.steps)[keep]
                ax.plot(steps, vals[keep], style, lw=0.9, ms=3, color=f"C{i % 10}",
                        label=f"{log.name} {col.split('_')[0]}")  # fmt: skip
    ax.set_xlabel("gradient steps", fontsize=8)
    ax.set_ylabel("NLL (solid: train, dashed: validation)", fontsize=8)
    ax.set_title(f"training curves: {Path(logs_dir).name}", fontsize=9)
    ax.legend(fontsize=5, ncol=2)
    ax.tick_params(labelsize=7)
    fig.tight_layout()
    return _save(fig, path)
