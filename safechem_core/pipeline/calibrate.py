"""Calibration from rollouts: KDE thresholds, the (window, n_peaks) grid, lead times.

Per component, the thresholds come from the non-zero variances of the successful episodes
(paper Eqs. 3-6, the registered calibrator). The grid (paper: w in {8, 9, 10} x n_peaks in
1..10 at theta_0.90) is trajectory-level: a positive is a failed episode, "detected" means the
switch rule fires at some step of it (offline, `safechem_core.switching.detect`). Per cell:
detection rate, false-alarm rate, F1 and the lead time (steps from the first firing to the
failure event, the episode's last step).

With `NominalSettings` ``demos`` (or ``auto`` and too few successful rollouts) the nominal
variances come from the demonstrations replayed through the ensemble instead
(`demo_variances`), which then also serve as the grid's negatives.
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..atomic import write_text
from ..datasets import file_sha256
from ..errors import CalibrationError, ConfigError
from ..interfaces import estimator_key_of
from ..plugins import get_host
from ..schemas import Thresholds, validate_model
from ..switching import detect
from .components import switcher_spec
from .config import CalibrationReport, GridCell, PipelineConfig
from .grid import cell_of, switcher_grid
from .plan import Plan, SizePlan, size_plan
from .rollouts import RolloutSet, load_rollouts
from .tables import csv_table, markdown_table

if TYPE_CHECKING:
    from ..interfaces import UncertaintyEstimator


def success_samples(rollouts: RolloutSet, components: list[int]) -> list[np.ndarray]:
    """Per component, the non-zero sigma2 of the successful episodes (1-D arrays)."""
    good = [s for s, ok in zip(rollouts.sigma2, rollouts.success) if ok]
    if not good:
        raise CalibrationError(
            f"{rollouts.path}: none of the {len(rollouts.sigma2)} rollouts succeeded, so there "
            "is no nominal variance to calibrate on. Fix: improve the policy, add episodes, "
            "or calibrate on the demonstrations (nominal.source 'auto' or 'demos')."
        )
    return _samples(good, components)


def demo_variances(
    estimator: UncertaintyEstimator, demos_path: str | os.PathLike[str], max_demos: int
) -> tuple[list[np.ndarray], list[str]]:
    """The ensemble's per-step variance along demonstrations (teacher-forced).

    The first `max_demos` demos of the ``mask/valid`` split (held out from every member),
    then of the rest, are stepped together as envs from a fresh state; an env whose demo has
    ended repeats its last observation and its steps are dropped.

    Returns:
        Per demo a `(T_d, A)` sigma2 array, and the demo names.
    """
    from ..datasets import read_robomimic

    ds = read_robomimic(demos_path, with_hash=False)
    valid = set(ds.masks.get("valid", []))
    ordered = [e for e in ds.episodes if e.name in valid]
    ordered += [e for e in ds.episodes if e.name not in valid]
    eps = ordered[:max_demos]
    if not eps:
        raise CalibrationError(f"{demos_path}: holds no demonstrations. Fix: collect some.")
    lengths = np.array([e.obs.shape[0] for e in eps])
    estimator.reset(n_envs=len(eps))
    sig: list[np.ndarray] = []
    for t in range(int(lengths.max())):
        obs = np.stack([e.obs[min(t, n - 1)] for e, n in zip(eps, lengths)])
        sig.append(np.asarray(estimator.predict(obs).sigma2, dtype=np.float64))
    stacked = np.stack(sig, axis=1)  # (E, T_max, A)
    return [stacked[e, :n] for e, n in enumerate(lengths)], [e.name for e in eps]


def with_demo_negatives(rollouts: RolloutSet, traces: list[np.ndarray]) -> RolloutSet:
    """`rollouts` plus the demo `traces` as successful (negative) episodes."""
    n = len(traces)
    return replace(
        rollouts,
        sigma2=[*rollouts.sigma2, *traces],
        success=np.concatenate([rollouts.success, np.ones(n, dtype=bool)]),
        violation_kind=[*rollouts.violation_kind, *([None] * n)],
        length=np.concatenate([rollouts.length, [t.shape[0] for t in traces]]).astype(int),
        seed=np.concatenate([rollouts.seed, -np.ones(n, dtype=int)]),
    )


def _size_of(cfg: PipelineConfig, ro: RolloutSet, plan: Plan | None) -> SizePlan:
    """The plan's entry of the (simulator, task, size) the rollouts were recorded for
    (resolved here when there is no plan or it has none)."""
    sim, task = str(ro.attrs.get("simulator", "")), str(ro.attrs.get("task", ""))
    size = int(ro.attrs.get("size", 0))
    if plan is not None and plan.has(sim, task, size):
        return plan.size(sim, task, size)
    return size_plan(cfg, sim, task, size)


def _nominal_from_demos(
    cfg: PipelineConfig, ro: RolloutSet, root: Path, plan: Plan | None = None
) -> tuple[RolloutSet, list[np.ndarray], Path]:
    """(the grid's episode set, the nominal traces, the demos file) (`NominalSettings`)."""
    nom = cfg.nominal
    task = str(ro.attrs.get("task", ""))
    path = Path(str(nom.demos).replace("{task}", task))
    path = path if path.is_absolute() else root / path
    if not path.exists():
        raise CalibrationError(
            f"{ro.path}: {int(ro.success.sum())} successful rollouts, and the demos file "
            f"{path} (nominal.demos) does not exist. Fix: point nominal.demos at the "
            "demonstrations the ensemble was trained on."
        )
    est: UncertaintyEstimator = _size_of(cfg, ro, plan).estimator.build()
    got = estimator_key_of(est)
    if ro.estimator is not None and est.identity is not None and est.identity != ro.estimator:
        raise CalibrationError(
            f"{ro.path}: its rollouts come from estimator {ro.estimator.key()} but the "
            f"configured estimator is {est.identity.key()}; thresholds would not match. Fix: "
            "calibrate with the config the rollouts were made with."
        )
    if ro.estimator_key and got != ro.estimator_key:
        raise CalibrationError(
            f"{ro.path}: its rollouts come from estimator {ro.estimator_key[:16]}... but the "
            f"configured estimator is {str(got)[:16]}...; thresholds would not match. Fix: "
            "calibrate with the config the rollouts were made with."
        )
    traces, _ = demo_variances(est, path, nom.max_demos)
    return with_demo_negatives(ro, traces), traces, path


def _samples(traces: list[np.ndarray], components: list[int]) -> list[np.ndarray]:
    cols = []
    for c in components:
        v = np.concatenate([s[:, c] for s in traces])
        cols.append(v[v > 0.0])
    return cols


def grid_search(
    rollouts: RolloutSet,
    theta: np.ndarray,
    components: list[int],
    windows: list[int],
    n_peaks: list[int],
    min_components: int = 3,
) -> list[GridCell]:
    """Trajectory-level detection of failed episodes for every (window, n_peaks), with the
    peak-window rule alone (`switching.detect`); the pipeline's grid is `grid.switcher_grid`,
    which replays whatever switcher the run uses and equals this for peak-window (tested)."""
    sig = rollouts.padded(components)
    cells = []
    for w in windows:
        for k in n_peaks:
            if k > w + 1:
                continue
            det = detect(
                sig,
                theta,
                window=w,
                n_peaks=k,
                min_components=min_components,
                latch=True,
                lengths=rollouts.length,
            )
            first = np.asarray(det.first_switch)
            cells.append(cell_of(first, rollouts, {"window": w, "n_peaks": k}))
    if not cells:
        raise CalibrationError(
            f"the grid windows={windows} x n_peaks={n_peaks} has no cell with n_peaks <= "
            "window + 1. Fix: widen the windows or lower n_peaks."
        )
    return cells


def choose(cells: list[GridCell]) -> GridCell:
    """Highest F1; ties: fewer false alarms, longer lead time, larger window, more peaks."""
    return max(
        cells,
        key=lambda c: (
            round(c.f1, 12),
            -c.false_alarm_rate,
            c.lead_time_steps or 0.0,
            tuple(c.settings.values()) if c.settings else (c.window or 0, c.n_peaks or 0),
        ),
    )


def calibrate_rollouts(
    cfg: PipelineConfig,
    rollouts_path: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    run_root: str | os.PathLike[str] | None = None,
    figure: bool = True,
    *,
    plan: Plan | None = None,
) -> CalibrationReport:
    """Calibrate one rollouts file; write thresholds.json, grid.{md,csv}, calibration.json.

    `plan`: the run's plan, whose estimator and switcher are used (resolved here without).

    Returns:
        The `CalibrationReport` (also written as ``calibration.json`` in `out_dir`).
    """
    ro = load_rollouts(rollouts_path)
    out = Path(out_dir)
    root = Path(run_root) if run_root is not None else out
    comps = list(cfg.components)
    calibrator = get_host().create("calibrator", cfg.calibrator.name, **cfg.calibrator.config)
    from_demos = _from_demos(cfg, ro)
    episodes, traces, demos = (
        _nominal_from_demos(cfg, ro, root, plan) if from_demos else (ro, [], None)
    )
    samples = _samples(traces, comps) if from_demos else success_samples(ro, comps)
    nominal_eps = (
        [t[:, comps] for t in traces]
        if from_demos
        else [s[:, comps] for s, ok in zip(ro.sigma2, ro.success) if ok]
    )
    thresholds: Thresholds = calibrator.calibrate(
        samples, tuple(cfg.quantiles), ro.estimator_key, components=comps, episodes=nominal_eps
    )
    thresholds = _bind(thresholds, ro, samples)
    theta = thresholds.theta_for(cfg.grid.quantile)
    obs = None if from_demos or not _needs_obs(cfg, plan) else _rollout_obs(ro)
    cells = switcher_grid(cfg, episodes, theta, comps, obs)
    best = choose(cells)
    thresholds = thresholds.model_copy(
        update={k: best.settings[k] for k in ("window", "n_peaks") if k in best.settings}
    )
    th_path = out / "thresholds.json"
    _save_unless_same(thresholds, th_path)
    write_grid(cells, best, out)
    report = CalibrationReport(
        simulator=str(ro.attrs.get("simulator", "")),
        task=str(ro.attrs.get("task", "")),
        size=int(ro.attrs.get("size", 0)),
        rollouts=_rel(Path(rollouts_path), root),
        rollouts_sha256=file_sha256(rollouts_path),
        estimator_key=ro.estimator_key,
        n_episodes=len(ro.sigma2),
        n_success=int(ro.success.sum()),
        n_failed=int((~ro.success).sum()),
        n_violations=sum(k is not None for k in ro.violation_kind),
        nominal_source="demos" if from_demos else "rollouts",
        n_nominal_demos=len(traces),
        nominal_demos=_rel(demos, root) if demos is not None else None,
        nominal_demos_sha256=file_sha256(demos) if demos is not None else None,
        thresholds=_rel(th_path, root),
        thresholds_sha256=file_sha256(th_path),
        grid_quantile=cfg.grid.quantile,
        min_components=cfg.grid.min_components,
        grid=cells,
        window=best.window,
        n_peaks=best.n_peaks,
        switcher=cfg.switcher.name,
        settings=best.settings,
        chosen_f1=best.f1,
    )
    from ..atomic import write_json

    write_json(out / "calibration.json", report.model_dump(mode="json"))
    if figure:
        from .figures import density_figure

        label = "success + demos (teacher-forced)" if from_demos else "success"
        density_figure(episodes, thresholds, comps, out / "density.png", nominal_label=label)
    return report


def _from_demos(cfg: PipelineConfig, ro: RolloutSet) -> bool:
    """Whether the nominal variances come from the demonstrations (`NominalSettings`)."""
    nom = cfg.nominal
    return nom.source == "demos" or (
        nom.source == "auto" and int(ro.success.sum()) < nom.min_success
    )


def _needs_obs(cfg: PipelineConfig, plan: Plan | None) -> bool:
    """Whether the run's switcher reads observations (the plan's, else resolved here)."""
    switcher = plan.switcher if plan is not None else switcher_spec(cfg)
    return bool(switcher.build().needs_obs)


def _save_unless_same(th: Thresholds, path: Path) -> None:
    """Write `th` to `path`, unless `path` already holds the same record.

    Why: a resumed run calibrates again, and every hybrid cell's ``config_hash`` includes the
    thresholds file's sha256 (`evaluate`'s row spec), so an unchanged record must keep its
    bytes. A file written before ``checkpoint_hash`` was renamed ``estimator_key`` holds the
    same record under the old key name: it is kept as written, and its cells resume.
    """
    if path.is_file():
        try:
            if Thresholds.load(path).model_dump(mode="json") == th.model_dump(mode="json"):
                return
        except ConfigError:
            pass  # unreadable or invalid: written afresh
    th.save(path)


def _bind(th: Thresholds, ro: RolloutSet, samples: list[np.ndarray]) -> Thresholds:
    """The thresholds with the rollouts' estimator identity and the range of the positive
    samples they were fitted on (a θ far outside it is refused when loaded), re-validated."""
    data = th.model_dump(mode="json")
    if ro.estimator is not None:
        data["estimator"] = ro.estimator.model_dump(mode="json")
    ranges = [[float(c.min()), float(c.max())] if c.size else None for c in samples]
    if all(r is not None for r in ranges):
        data["sample_range"] = ranges
    bound: Thresholds = validate_model(Thresholds, data, source="calibrated thresholds")
    return bound


def write_grid(cells: list[GridCell], best: GridCell, out: Path) -> None:
    """grid.csv and grid.md (the chosen cell in bold), a row per cell."""
    names = list(best.settings)
    head = [
        *names,
        "detection_rate",
        "false_alarm_rate",
        "F1",
        "lead_time_steps",
        "lead_time_violation_steps",
        "pre_emptive_fraction",
    ]
    rows = [
        [
            *(c.settings.get(n) for n in names),
            c.detection_rate,
            c.false_alarm_rate,
            c.f1,
            c.lead_time_steps,
            c.lead_time_violation_steps,
            c.pre_emptive_fraction,
        ]
        for c in cells
    ]
    write_text(out / "grid.csv", csv_table(head, rows))
    write_text(out / "grid.md", markdown_table(head, rows, bold_row=cells.index(best)))


def _rollout_obs(ro: RolloutSet) -> list[np.ndarray]:
    """The rollouts' observations `(T, 29)` per episode (for switchers that read them)."""
    from ..datasets import read_robomimic

    episodes = read_robomimic(ro.path, with_hash=False).episodes
    return [np.asarray(ep.obs, dtype=np.float64) for ep in episodes]


def _rel(path: Path, root: Path) -> str:
    try:
        return str(path.resolve().relative_to(root.resolve()))
    except ValueError:
        return str(path)
