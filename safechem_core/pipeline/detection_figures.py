"""Figures of the detector metrics: ROC curves, lead-time and switch-time histograms, traces of
failing test episodes with their θ lines (matplotlib, imported lazily)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..layout import CONTROL_DT_S
from ..metrics.events import FailureEvents
from .config import DetectorMetrics
from .figures import _log_axis, _plt, _save


def _label(m: DetectorMetrics) -> str:
    q = f" θ{m.quantile:.2f}" if m.quantile is not None and m.detector != "signal" else ""
    cal = f" ({m.calibrator})" if m.calibrator and m.calibrator != "kde" else ""
    auc = f", AUROC {m.auroc:.2f}" if m.auroc is not None else ""
    return f"{m.detector}{q}{cal}{auc}"


def roc_figure(metrics: list[DetectorMetrics], title: str, path: str | os.PathLike[str]) -> Path:
    """Every detector's episode-level ROC on one (simulator, task, size), with the chance line."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.2, 4.4))
    ax.plot([0, 1], [0, 1], color="0.6", ls=":", lw=1, label="chance (random trigger)")
    for m in metrics:
        if m.roc_fpr:
            ax.step(m.roc_fpr, m.roc_tpr, where="post", lw=1.2, label=_label(m))
        if m.fpr is not None and m.tpr is not None:
            ax.plot([m.fpr], [m.tpr], "o", ms=4, color=ax.lines[-1].get_color())
    ax.set_xlabel("false-positive rate (successful episodes it fires on)", fontsize=8)
    ax.set_ylabel("true-positive rate (failed episodes it fires on)", fontsize=8)
    ax.set_title(title + "  (dots: operating points)", fontsize=9)
    ax.legend(fontsize=6, loc="lower right")
    ax.set_xlim(-0.02, 1.02)
    ax.set_ylim(-0.02, 1.02)
    fig.tight_layout()
    return _save(fig, path)


def timing_figure(
    metrics: list[DetectorMetrics], success: np.ndarray, title: str, path: str | os.PathLike[str]
) -> Path:
    """Lead times (event - first firing, s) and first-firing times split by outcome."""
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 3.2))
    for m in metrics:
        if m.lead_time_steps:
            a1.hist(np.asarray(m.lead_time_steps) * CONTROL_DT_S, bins=20, alpha=0.5,
                    label=_label(m))  # fmt: skip
        ff = np.asarray(m.first_fire_steps)
        if ff.size == success.size and ff.size:
            ok = success & (ff >= 0)
            bad = ~success & (ff >= 0)
            a2.hist(ff[bad] * CONTROL_DT_S, bins=20, alpha=0.5, label=f"{_label(m)}: failed")
            a2.hist(ff[ok] * CONTROL_DT_S, bins=20, alpha=0.5, histtype="step", lw=1.5,
                    label=f"{_label(m)}: successful (false alarms)")  # fmt: skip
    a1.axvline(0, color="k", lw=0.8)
    a1.set_xlabel("lead time before the failure event (s; > 0: pre-emptive)", fontsize=8)
    a2.set_xlabel("first firing (s since the episode's start)", fontsize=8)
    for a in (a1, a2):
        a.set_ylabel("episodes", fontsize=8)
        a.tick_params(labelsize=7)
        if a.get_legend_handles_labels()[0]:
            a.legend(fontsize=5)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return _save(fig, path)


def failing_traces_figure(
    sigma2: list[np.ndarray],
    theta: np.ndarray,
    components: list[int],
    first_fire: np.ndarray,
    events: FailureEvents,
    title: str,
    path: str | os.PathLike[str],
    n_max: int = 4,
) -> Path | None:
    """sigma2 of up to `n_max` failed test episodes, each component with its θ (dashed, same
    colour), the first firing (red) and the failure event (black)."""
    failed = np.flatnonzero(events.failed)[:n_max]
    if failed.size == 0:
        return None
    plt = _plt()
    fig, axes = plt.subplots(1, failed.size, figsize=(3.6 * failed.size, 3.0), squeeze=False)
    for ax, e in zip(axes.flat, failed):
        s = np.asarray(sigma2[e])[:, components]
        for j, c in enumerate(components):
            line = ax.plot(np.maximum(s[:, j], 1e-12), lw=0.8, label=f"joint {c + 1}")[0]
            ax.axhline(theta[j], color=line.get_color(), ls="--", lw=0.6)
        if first_fire[e] >= 0:
            ax.axvline(first_fire[e], color="r", lw=1.2, label="first firing")
        ax.axvline(events.event_step[e], color="k", lw=1.0, label=f"{events.kind[e]} event")
        ax.set_yscale("log")
        _log_axis(ax.yaxis)
        ax.set_xlabel("step (50 Hz)", fontsize=7)
        ax.tick_params(labelsize=7)
        ax.set_title(f"test episode {e}: {events.kind[e]}", fontsize=8)
    axes.flat[0].set_ylabel("σ² (dashed: θ of the same joint)", fontsize=7)
    axes.flat[-1].legend(fontsize=5, loc="upper right")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return _save(fig, path)


def write_detection_figures(
    detection: list[DetectorMetrics],
    cell_dir: Path,
    thresholds: dict[tuple[str, str, int], Path],
    grid_quantile: float,
    n_groups: int,
    out: Path,
) -> list[Path]:
    """ROC, timing and failing-trace figures per (simulator, task, size) into `out`."""
    from ..metrics import failure_events
    from ..progress import task_potential
    from ..schemas import Thresholds
    from .detection import test_traces_of

    paths: list[Path] = []
    keys = sorted({(m.simulator, m.task, m.size) for m in detection})
    for sim, task, size in keys:
        ms = [m for m in detection if (m.simulator, m.task, m.size) == (sim, task, size)]
        title = f"{sim}/{task} M={size}: held-out test episodes"
        stem = f"{sim}__{task}__m{size}"
        paths.append(roc_figure(ms, title, out / f"roc__{stem}.png"))
        shipped = [m for m in ms if m.shipped and m.first_fire_steps]
        ids = [f"{sim}__{task}__ensemble__m{size}__none__g{g}" for g in range(n_groups)]
        traces = test_traces_of(cell_dir, ids)
        if traces is None or not shipped:
            continue
        paths.append(timing_figure(shipped, traces.success, title, out / f"timing__{stem}.png"))
        main = next((m for m in shipped if m.quantile == grid_quantile), shipped[0])
        th = Thresholds.load(thresholds[(sim, task, size)])
        pots = [task_potential(o) for o in traces.obs]
        events = failure_events(traces.success, traces.violation, traces.length, pots)
        fig = failing_traces_figure(
            traces.sigma2,
            th.theta_for(float(main.quantile or grid_quantile)),
            list(th.components),
            np.asarray(main.first_fire_steps),
            events,
            f"{title}: failing episodes, {_label(main)}",
            out / f"failing__{stem}.png",
        )
        if fig is not None:
            paths.append(fig)
    return paths
