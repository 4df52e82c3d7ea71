"""Does the shield know *when*? Detector metrics on the held-out test episodes of a sweep.

Protocol: θ and the grid cell are chosen on the calibration rollouts; the test episodes are the
sweep's ensemble-alone episodes (seeds disjoint from calibration, checked by `PipelineConfig`),
whose per-step sigma2 and observations the ensemble-alone cells record (`traces`). Every
detector is replayed offline over them — exactly the switcher the Shield runs, step by step, so
on the same seed the hybrid switches where the replay first fires — and scored per episode
(`safechem_core.metrics`). Detectors per (simulator, task, size):

* the shipped one: the configured switcher with each evaluated θ_q and the calibrated window /
  n_peaks; with a burn-in variant at the grid's θ (the step-0 artifact);
* ``signal``: the mean over the episode of the monitored sigma2 / θ (no rule: how separable the
  raw signal is). It is confounded by the episode's length: the members disagree most in an
  episode's first steps, so an episode that ends early (a violation) scores high for being short;
* ``signal-per-step`` (when the calibration rollouts are at hand): the mean over the episode of
  sigma2 / the successful calibration rollouts' median sigma2 at the same step, so each step is
  compared with successes at that step and the length confound goes (no rule, no θ). Only the
  steps that half of those successes still run are scored: past them a slow episode would be
  compared with the slowest successes, or with none, and score for being long (a timeout's late
  steps ranked PyBullet insertion's failures at 0.997 that way, against 0.82 on the steps half
  the successes run; the progress monitor is the detector for lateness);
* ``progress`` (when registered): the progress timeout, which needs no θ;
* ``conformal`` (when registered and not the run's calibrator): split-conformal θ fitted on the
  same calibration rollouts, with the run's window / n_peaks.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import SafechemError
from ..interfaces import Switcher
from ..layout import CONTROL_DT_S
from ..metrics import (
    auroc,
    bootstrap_ci,
    failure_events,
    false_alarms_per_minute,
    lead_times,
    roc_curve,
    tpr_at_fpr,
    wilson_interval,
)
from ..metrics.events import FailureEvents
from ..plugins import get_host
from ..progress import task_potential
from ..schemas import Thresholds
from .components import make_switcher
from .config import DetectorMetrics, PipelineConfig
from .grid import chosen_settings
from .traces import TRACES_SUFFIX, TestTraces, load_traces

if TYPE_CHECKING:
    from .rollouts import RolloutSet

#: fits θ of the ``conformal`` calibrator to a row's calibration rollouts (`conformal_on_rollouts`)
ConformalFit = Callable[[Thresholds, "RolloutSet"], Thresholds | None]

#: a step's reference (``signal-per-step``) needs this many successful calibration episodes still
#: running at it, and at least `REFERENCE_FRACTION` of them; later steps are not scored
MIN_REFERENCE_EPISODES = 5
REFERENCE_FRACTION = 0.5

#: steps of the burn-in variant: the members start from a zero LSTM state and disagree most in
#: the first steps (measured: mean sigma2 at step 0 ~20x that at step 50)
BURN_IN_STEPS = 10


def replay(
    switcher: Switcher, traces: TestTraces, theta: np.ndarray, components: list[int]
) -> tuple[np.ndarray, np.ndarray]:
    """Run `switcher` over every test episode at once (episodes as envs).

    Returns:
        `(episode_score (E,), first_fire (E,))`: the highest per-step score within each
        episode (the decision's `score`, or 1/0 where the switcher has none) and its first
        switching step (-1: never).
    """
    sig = traces.padded_sigma2(components)
    n_ep, horizon, _ = sig.shape
    obs = traces.padded_obs() if switcher.needs_obs else None
    switcher.reset(n_envs=n_ep)
    best = np.full(n_ep, -np.inf)
    first = np.full(n_ep, -1, dtype=np.int64)
    for t in range(horizon):
        live = t < traces.length
        d = switcher.decide(sig[:, t], theta, obs=obs[:, t] if obs is not None else None)
        fired = np.asarray(d.switch, dtype=bool)
        score = d.score if d.score is not None else fired.astype(float)
        best = np.where(live, np.maximum(best, np.asarray(score, dtype=np.float64)), best)
        new = live & fired & (first < 0)
        first[new] = t
    return np.where(np.isfinite(best), best, 0.0), first


def _bound_statement(th: Thresholds, window: int, burn_in: int, min_components: int) -> str | None:
    """The calibrator's false-alarm statement, and whether this cell is inside its scope."""
    fa = th.false_alarm
    if fa is None:
        return None
    inside = (
        (fa.window is None or window <= fa.window)
        and burn_in >= fa.burn_in
        and min_components == fa.min_components
    )
    scope = (
        "this cell is inside its scope"
        if inside
        else (
            f"this cell (window {window}, burn_in {burn_in}, min_components {min_components}) is "
            f"OUTSIDE its scope (window <= {fa.window}, burn_in >= {fa.burn_in}, min_components "
            f"{fa.min_components}), so it does not apply"
        )
    )
    return f"{fa.statement} ({scope})"


def score_metrics(
    head: dict[str, Any],
    traces: TestTraces,
    events: FailureEvents,
    score: np.ndarray,
    first_fire: np.ndarray | None,
) -> DetectorMetrics:
    """Every metric of one detector from its episode scores and first firings."""
    failed = events.failed
    n_pos, n_neg = int(failed.sum()), int((~failed).sum())
    curve = roc_curve(failed, score)
    area = auroc(failed, score)
    ci = bootstrap_ci(lambda i: auroc(failed[i], score[i]), failed.size, 500, seed=0)
    out: dict[str, Any] = dict(head)
    out.update(
        n_test=int(failed.size),
        n_failed=n_pos,
        n_success=n_neg,
        auroc=area,
        auroc_ci=list(ci) if ci else None,
        roc_fpr=curve.fpr.round(6).tolist() if curve else [],
        roc_tpr=curve.tpr.round(6).tolist() if curve else [],
        tpr_at_fpr05=tpr_at_fpr(curve, 0.05),
        tpr_at_fpr10=tpr_at_fpr(curve, 0.10),
        f1_fire_always=2 * n_pos / (2 * n_pos + n_neg) if n_pos else 0.0,
        fire_rate=0.0,
    )
    if first_fire is not None:
        fired = first_fire >= 0
        tp, fp = int(np.sum(fired & failed)), int(np.sum(fired & ~failed))
        fn = n_pos - tp
        lead = lead_times(first_fire, events)
        out.update(
            tpr=tp / n_pos if n_pos else None,
            tpr_ci=_ci(tp, n_pos),
            fpr=fp / n_neg if n_neg else None,
            fpr_ci=_ci(fp, n_neg),
            precision=tp / (tp + fp) if tp + fp else None,
            accuracy=(tp + n_neg - fp) / failed.size if failed.size else None,
            f1=2 * tp / (2 * tp + fp + fn) if (2 * tp + fp + fn) else 0.0,
            fire_rate=float(fired.mean()) if fired.size else 0.0,
            lead_time_steps=lead.astype(int).tolist(),
            lead_time_median_s=float(np.median(lead)) * CONTROL_DT_S if lead.size else None,
            lead_time_iqr_s=(np.percentile(lead, [25, 75]) * CONTROL_DT_S).tolist()
            if lead.size
            else None,
            pre_emptive_fraction=float(np.mean(lead > 0)) if lead.size else None,
            false_alarms_per_min=false_alarms_per_minute(
                first_fire, ~failed, traces.length, CONTROL_DT_S
            ),
            first_fire_steps=first_fire.astype(int).tolist(),
        )
    return DetectorMetrics.model_validate(out)


def step_reference(
    sigma2: Sequence[np.ndarray], success: Sequence[bool] | np.ndarray, components: list[int]
) -> np.ndarray | None:
    """`(T, A)`: per step t and monitored component, the median sigma2 of the successful
    episodes still running at t, up to the last step that `REFERENCE_FRACTION` of them and at
    least `MIN_REFERENCE_EPISODES` reach (None with fewer successes)."""
    eps = [np.asarray(s)[:, components] for s, ok in zip(sigma2, success) if ok]
    if len(eps) < MIN_REFERENCE_EPISODES:
        return None
    running = max(MIN_REFERENCE_EPISODES, int(np.ceil(REFERENCE_FRACTION * len(eps))))
    horizon = int(np.sort([e.shape[0] for e in eps])[-running])
    padded = np.full((len(eps), horizon, len(components)), np.nan)
    for k, e in enumerate(eps):
        padded[k, : min(horizon, e.shape[0])] = e[:horizon]
    return np.maximum(np.nanmedian(padded, axis=0), np.finfo(np.float64).tiny)


def per_step_signal(traces: TestTraces, reference: np.ndarray, components: list[int]) -> np.ndarray:
    """Per test episode: the mean over its steps and components of sigma2 / `reference` at the
    same step, on the steps inside the reference's horizon only."""
    out = []
    for s, n in zip(traces.sigma2, traces.length):
        m = min(int(n), reference.shape[0])
        out.append(float(np.mean(np.asarray(s)[:m, components] / reference[:m])))
    return np.asarray(out)


def _ci(k: int, n: int) -> list[float] | None:
    ci = wilson_interval(k, n)
    return list(ci) if ci else None


def test_traces_of(cell_dir: Path, cell_ids: list[str]) -> TestTraces | None:
    """The ensemble-alone traces of these cells (all groups), or None if any is missing."""
    paths = [cell_dir / f"{c}{TRACES_SUFFIX}" for c in cell_ids]
    if not paths or not all(p.exists() for p in paths):
        return None
    return load_traces(paths)


def _calibration_f1(th_path: Path, settings: dict[str, Any]) -> float | None:
    cal = th_path.parent / "calibration.json"
    if not cal.exists():
        return None
    data = json.loads(cal.read_text(encoding="utf-8"))
    for c in data.get("grid", []):
        cell = c.get("settings") or {"window": c.get("window"), "n_peaks": c.get("n_peaks")}
        if all(cell.get(k) == v for k, v in settings.items()):
            return float(c["f1"])
    return None


def detectors_for(
    cfg: PipelineConfig,
    sim: str,
    task: str,
    size: int,
    th_path: Path,
    traces: TestTraces,
    conformal: ConformalFit | None = None,
    calibration: RolloutSet | None = None,
) -> list[DetectorMetrics]:
    """Every detector's metrics on one (simulator, task, size)'s test episodes (`calibration`:
    its calibration rollouts, for ``signal-per-step``'s reference and the `conformal` θ)."""
    th = Thresholds.load(th_path)
    comps = list(th.components)
    pots = [task_potential(o) for o in traces.obs]
    events = failure_events(traces.success, traces.violation, traces.length, pots)
    host = get_host()
    chosen = chosen_settings(th_path) or {
        "window": th.window if th.window is not None else 10,
        "n_peaks": th.n_peaks if th.n_peaks is not None else 8,
    }
    w = int(chosen.get("window", 0))
    name = cfg.switcher.name
    base = {"simulator": sim, "task": task, "size": size}
    out = []
    quantiles = [float(q) for q in cfg.evaluation.quantiles if q != "none"]

    def peak(theta_rec: Thresholds, q: float, label: str, burn_in: int = 0) -> DetectorMetrics:
        settings = dict(chosen, **({"burn_in": burn_in} if burn_in else {}))
        sw = make_switcher(cfg, settings)
        score, first = replay(sw, traces, theta_rec.theta_for(q), comps)
        head = dict(base, quantile=q, settings=settings, calibrator=label)
        head["shipped"] = burn_in == 0 and label == cfg.calibrator.name
        head["detector"] = f"{name} " + " ".join(f"{k}={v}" for k, v in settings.items())
        head["score"] = "max over steps of the switcher's score (fires at >= 1)"
        if burn_in == 0 and label == cfg.calibrator.name and q == cfg.grid.quantile:
            head["calibration_f1"] = _calibration_f1(th_path, chosen)
        head["statement"] = _bound_statement(theta_rec, w, burn_in, cfg.grid.min_components)
        return score_metrics(head, traces, events, score, first)

    for q in quantiles:
        out.append(peak(th, q, cfg.calibrator.name))
    q0 = cfg.grid.quantile if cfg.grid.quantile in quantiles else (quantiles or [0.9])[0]
    if "burn_in" in host.config_model("switcher", name).model_fields:
        out.append(peak(th, q0, cfg.calibrator.name, burn_in=BURN_IN_STEPS))
    theta0 = th.theta_for(q0)
    signal = np.array(
        [float(np.mean(s[: int(n), comps] / theta0)) for s, n in zip(traces.sigma2, traces.length)]
    )
    out.append(
        score_metrics(
            dict(base, quantile=q0, detector="signal", calibrator=cfg.calibrator.name,
                 score="mean over steps and components of sigma2 / θ (no rule)"),
            traces, events, signal, None,
        )
    )  # fmt: skip
    if calibration is not None:
        out += _per_step_metrics(base, traces, events, calibration, comps)
    ref = cfg.evaluation.progress_baseline
    if ref is not None and ref.name in host.available("switcher"):
        sw = host.create("switcher", ref.name, **ref.config)
        score, first = replay(sw, traces, theta0, comps)
        head = dict(base, quantile=None, detector=ref.name, settings=dict(ref.config))
        head["score"] = "max over steps of stalled time / stall_s"
        out.append(score_metrics(head, traces, events, score, first))
        shipped = next((m for m in out if m.shipped and m.quantile == q0), None)
        out.append(_any_of(cfg, shipped, out[-1], traces, events, theta0, comps, q0))
    if conformal is not None and calibration is not None:
        alt = conformal(th, calibration)
        if alt is not None:
            for q in quantiles:
                out.append(peak(alt, q, "conformal"))
    return out


def _per_step_metrics(
    base: dict[str, Any],
    traces: TestTraces,
    events: FailureEvents,
    calibration: RolloutSet,
    comps: list[int],
) -> list[DetectorMetrics]:
    """``signal-per-step`` against `calibration`'s successes ([] with too few of them)."""
    reference = step_reference(calibration.sigma2, calibration.success, comps)
    if reference is None:
        return []
    head = dict(base, quantile=None, detector="signal-per-step", calibrator=None)
    head["score"] = ("mean over steps and components of sigma2 / the successful calibration "
                     "rollouts' median sigma2 at the same step, on the steps half of them still "
                     "run (no rule, no θ)")  # fmt: skip
    return [score_metrics(head, traces, events, per_step_signal(traces, reference, comps), None)]


def _any_of(
    cfg: PipelineConfig,
    shipped: DetectorMetrics | None,
    progress: DetectorMetrics,
    traces: TestTraces,
    events: FailureEvents,
    theta: np.ndarray,
    comps: list[int],
    q: float,
) -> DetectorMetrics:
    """The shipped switcher OR the progress timeout, with how their false alarms compose."""
    host = get_host()
    peak = next(
        (
            m
            for m in [shipped]
            if m is not None and m.quantile == q and m.detector.startswith(cfg.switcher.name)
        ),
        None,
    )
    known = host.config_model("switcher", cfg.switcher.name).model_fields
    mine = {**cfg.switcher.config, **(peak.settings if peak else {})}
    children = [
        {"name": cfg.switcher.name, "config": {k: v for k, v in mine.items() if k in known}},
        {"name": progress.detector, "config": dict(progress.settings)},
    ]
    sw = host.create("switcher", "any-of", switchers=children)
    score, first = replay(sw, traces, theta, comps)
    head = dict(
        simulator=progress.simulator, task=progress.task, size=progress.size, quantile=q,
        detector=f"any-of({cfg.switcher.name}, {progress.detector})",
        calibrator=cfg.calibrator.name,
        settings={"switchers": children}, score="max of the children's scores",
    )  # fmt: skip
    rates = [m.fpr for m in (peak, progress) if m is not None and m.fpr is not None]
    if len(rates) == 2:
        bound = type(sw).false_alarm_bound(rates)
        head["statement"] = (
            f"any-of fires when either child does: its false-alarm rate is at most the union "
            f"bound min(1, {rates[0]:.3f} + {rates[1]:.3f}) = {bound:.3f} (children on test)"
        )
    return score_metrics(head, traces, events, score, first)


def run_detection(
    cfg: PipelineConfig,
    thresholds: dict[tuple[str, str, int], Path],
    cell_dir: Path,
    rollouts_of: Callable[[str, str, int], Path] | None = None,
) -> tuple[list[DetectorMetrics], list[str]]:
    """Detector metrics for every calibrated (simulator, task, size) with test traces
    (`rollouts_of`: the calibration rollouts' file, read once a row for ``signal-per-step``
    and the ``conformal`` θ).

    Returns:
        `(metrics, skipped)`: `skipped` says which rows had no test traces or thresholds.
    """
    ev = cfg.evaluation
    fit = conformal_on_rollouts(cfg) if rollouts_of is not None else None
    metrics: list[DetectorMetrics] = []
    skipped: list[str] = []
    for sim in cfg.simulators:
        for task in cfg.tasks:
            for size in cfg.calibration_sizes():
                where = f"{sim}/{task} M={size}"
                th_path = thresholds.get((sim, task, size))
                if th_path is None or not th_path.exists():
                    skipped.append(f"{where}: no thresholds")
                    continue
                if "none" not in ev.quantiles:
                    skipped.append(
                        f"{where}: no ensemble-alone rows (add 'none' to evaluation.quantiles)"
                    )
                    continue
                ids = [f"{sim}__{task}__ensemble__m{size}__none__g{g}" for g in range(ev.n_groups)]
                traces = test_traces_of(cell_dir, ids)
                if traces is None:
                    skipped.append(f"{where}: ensemble-alone test traces missing")
                    continue
                try:
                    cal = _calibration_rollouts(rollouts_of, sim, task, size)
                    metrics += detectors_for(cfg, sim, task, size, th_path, traces, fit, cal)
                except SafechemError as exc:
                    skipped.append(f"{where}: {exc}")
    return metrics, skipped


def _calibration_rollouts(
    rollouts_of: Callable[[str, str, int], Path] | None, sim: str, task: str, size: int
) -> RolloutSet | None:
    """The row's calibration rollouts (None without them)."""
    from .rollouts import load_rollouts

    path = rollouts_of(sim, task, size) if rollouts_of is not None else None
    return load_rollouts(path) if path is not None and path.exists() else None


def conformal_on_rollouts(cfg: PipelineConfig) -> ConformalFit | None:
    """θ from the ``conformal`` calibrator on the same calibration rollouts as the run's θ
    (None when it is not registered or is the run's calibrator already)."""
    host = get_host()
    if "conformal" not in host.available("calibrator") or cfg.calibrator.name == "conformal":
        return None

    def fit(th: Thresholds, ro: RolloutSet) -> Thresholds | None:
        comps = list(th.components)
        eps = [s[:, comps] for s, ok in zip(ro.sigma2, ro.success) if ok]
        cols = [
            np.concatenate([e[:, i] for e in eps]) if eps else np.zeros(0)
            for i in range(len(comps))
        ]
        try:
            out: Thresholds = host.create("calibrator", "conformal").calibrate(
                [c[c > 0] for c in cols],
                tuple(th.quantiles),
                th.estimator_key,
                components=comps,
                episodes=eps,
            )
        except SafechemError:
            return None  # too few successful episodes for the conformal quantile
        return out

    return fit
