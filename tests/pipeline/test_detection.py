"""Does the shield know when? The detector metrics, the matched random trigger, the warnings."""

from __future__ import annotations

import json

import numpy as np
import pytest
from sklearn.metrics import roc_auc_score

from safechem_core.pipeline.config import PipelineConfig
from safechem_core.pipeline.detection import step_reference
from safechem_core.pipeline.evaluate import run_sweep
from safechem_core.pipeline.rollouts import load_rollouts
from safechem_core.pipeline.run_dir import RunDir
from safechem_core.pipeline.stages import stage_calibrate, stage_rollouts, thresholds_of
from safechem_core.schemas import Thresholds
from tests.pipeline.pipeline_helpers import small_pipeline_config
from tests.run_helpers import builtins_host, copy_run

pytestmark = pytest.mark.slow  # toy pipelines: rollouts, calibration, evaluation


def _plain_first_fire(sig: np.ndarray, theta: np.ndarray, w: int, k: int, m: int) -> tuple:
    """The paper's rule, written out: D[i,t] = #{j in [t-w, t]: s[j,i] >= θ_i} >= k; switch
    when at least m components are flagged. Returns (first switching step, episode score)."""
    first, score = -1, 0.0
    for t in range(sig.shape[0]):
        counts = [sum(sig[j, i] >= theta[i] for j in range(max(0, t - w), t + 1)) for i in
                  range(sig.shape[1])]  # fmt: skip
        kth = sorted(counts, reverse=True)[m - 1]
        score = max(score, kth / k)
        if first < 0 and kth >= k:
            first = t
    return first, score


@pytest.fixture(scope="module")
def swept(evaluated_once, tmp_path_factory):
    """The sweep of `small_config` over its calibrated run, for the tests below, which only
    read it: the shared evaluated run's cells, swept again without figures (every cell is
    current, so the report is computed from them and nothing reruns)."""
    run = RunDir(copy_run(evaluated_once, tmp_path_factory.mktemp("swept") / "run"))
    cfg = small_pipeline_config()
    with builtins_host():
        report = run_sweep(
            cfg, thresholds_of(run, cfg), run.evaluation, figures=False, rollouts_of=run.rollouts
        )
    return run, cfg, report, run.evaluation


def test_metrics_equal_a_plain_recomputation_from_the_raw_arrays(swept) -> None:
    run, cfg, report, ev = swept
    th = Thresholds.load(run.thresholds("toy", "toy", 4))
    shipped = [
        m for m in report.detection
        if m.quantile == 0.9 and m.detector.startswith("peak-window")
        and "burn_in" not in m.settings and m.calibrator == "kde"
    ]  # fmt: skip
    assert len(shipped) == 1
    m = shipped[0]
    firsts, scores, failed = [], [], []
    for g in range(cfg.evaluation.n_groups):
        with np.load(ev / "cells" / f"toy__toy__ensemble__m4__none__g{g}.traces.npz") as z:
            off, sig, ok = z["offsets"], z["sigma2"], z["success"]
        for e in range(off.size - 1):
            f, s = _plain_first_fire(
                sig[off[e] : off[e + 1]][:, th.components], th.theta_for(0.9), th.window,
                th.n_peaks, cfg.grid.min_components,
            )  # fmt: skip
            firsts.append(f)
            scores.append(s)
            failed.append(not ok[e])
    assert m.first_fire_steps == firsts
    y, fired = np.array(failed), np.array(firsts) >= 0
    assert m.n_test == y.size and m.n_failed == int(y.sum())
    assert m.auroc == pytest.approx(roc_auc_score(y, scores))
    assert m.tpr == pytest.approx(fired[y].mean()) and m.fpr == pytest.approx(fired[~y].mean())
    tp, fp, fn = (fired & y).sum(), (fired & ~y).sum(), (~fired & y).sum()
    assert m.f1 == pytest.approx(2 * tp / (2 * tp + fp + fn))
    assert m.accuracy == pytest.approx((fired == y).mean())
    assert m.f1_fire_always == pytest.approx(2 * y.sum() / (2 * y.sum() + (~y).sum()))


def test_the_per_step_signal_is_scored_against_the_calibration_successes(swept) -> None:
    run, cfg, report, ev = swept
    th = Thresholds.load(run.thresholds("toy", "toy", 4))
    m = next(x for x in report.detection if x.detector == "signal-per-step")
    ro = load_rollouts(run.rollouts("toy", "toy", 4))
    ref = step_reference(ro.sigma2, ro.success, list(th.components))
    scores, failed = [], []
    for g in range(cfg.evaluation.n_groups):
        with np.load(ev / "cells" / f"toy__toy__ensemble__m4__none__g{g}.traces.npz") as z:
            off, sig, ok = z["offsets"], z["sigma2"], z["success"]
        for e in range(off.size - 1):
            s = sig[off[e] : off[e + 1]][:, th.components]
            scores.append(np.mean(s / ref[np.minimum(np.arange(len(s)), len(ref) - 1)]))
            failed.append(not ok[e])
    assert m.quantile is None and m.n_test == len(scores)
    assert m.auroc == pytest.approx(roc_auc_score(failed, scores))


def test_the_hybrid_switches_where_the_offline_replay_first_fires(swept) -> None:
    # on the same seed the ensemble alone and the shield act alike until the switch, so the
    # replay over the ensemble-alone episode must fire exactly where the shield switched
    _, cfg, report, ev = swept
    m = next(x for x in report.detection if x.quantile == 0.9 and x.detector.startswith("peak"))
    seeds = []
    for g in range(cfg.evaluation.n_groups):
        seeds += json.loads(
            (ev / "cells" / f"toy__toy__ensemble__m4__none__g{g}.json").read_text()
        )["seeds"]
    hybrid = {}
    for g in range(cfg.evaluation.n_groups):
        cell = json.loads((ev / "cells" / f"toy__toy__hybrid__m4__q0.90__g{g}.json").read_text())
        hybrid.update(dict(zip(cell["seeds"], cell["switch_step"])))
    assert [hybrid[s] for s in seeds] == m.first_fire_steps


def test_random_trigger_matches_the_shields_interventions(calibrated, tmp_path) -> None:
    run, small = calibrated  # the rollouts and thresholds do not depend on the evaluation's size
    cfg = small.model_copy(deep=True)
    cfg.evaluation.episodes_per_group = 30
    cfg.evaluation.n_envs = 30  # one batch a group: the same episodes (test_rollouts.py)
    report = run_sweep(cfg, thresholds_of(run, cfg), tmp_path / "ev", figures=False)
    assert report.triggers, "every hybrid row has its matched random trigger"
    for c in report.triggers:
        n = c.n_episodes
        sd = np.sqrt(max(c.shield_intervention * (1 - c.shield_intervention), 1 / n) / n)
        assert abs(c.random_intervention - c.shield_intervention) <= 3 * sd
        # the random trigger cannot know which episodes fail: on the toy it must do worse
        assert c.verdict == "better" and c.success_diff > 0
    rows = {(r.mode, r.quantile) for r in report.rows}
    assert ("random", 0.9) in rows and ("random", 0.99) in rows
    assert report.headline.startswith("The shield beats the random trigger")


def _run(tmp_path, risk: float, name: str) -> list:
    cfg = PipelineConfig.model_validate(
        {
            "estimator": {"name": "toy-risky", "config": {"risk": risk}},
            "rollouts": {"n_episodes": 50, "n_envs": 50},  # one batch: the same episodes
            "nominal": {"min_success": 2},
            "grid": {"windows": [10], "n_peaks": [2, 4, 8]},
            "evaluation": {"sizes": [4], "quantiles": ["none", 0.9], "n_groups": 1,
                           "episodes_per_group": 30, "n_envs": 30, "n_traces": 0},
        }
    )  # fmt: skip
    run = RunDir(tmp_path / name)
    run.write_config(cfg)
    stage_rollouts(run, cfg)
    stage_calibrate(run, cfg)
    return run_sweep(cfg, thresholds_of(run, cfg), run.evaluation, figures=False).warnings


def test_the_summary_warns_on_a_run_like_the_old_demo_and_not_on_a_healthy_one(
    tmp_path, host
) -> None:
    # the old README demo: a handful of the 50 calibration rollouts succeed
    bad = {w.code: w for w in _run(tmp_path, 0.94, "bad") if not w.ok}
    assert "calibration-successes" in bad
    assert "θ fitted on" in bad["calibration-successes"].message
    healthy = _run(tmp_path, 0.3, "ok")
    failed = [w for w in healthy if not w.ok]
    assert not failed, [w.message for w in failed]
    assert {"calibration-successes", "false-alarms", "auroc", "fire-always"} <= {
        w.code for w in healthy
    }
    keys = [(w.code, w.where) for w in healthy]
    assert len(keys) == len(set(keys)), "each check once per row (variants are not re-checked)"


def test_calibration_and_test_seeds_must_be_disjoint() -> None:
    with pytest.raises(ValueError, match="held out"):
        PipelineConfig.model_validate(
            {"rollouts": {"seed": 1_000_010}, "evaluation": {"seed": 1_000_000}}
        )


def test_the_combined_detector_states_how_false_alarms_compose(swept) -> None:
    _, _, report, _ = swept
    combo = [m for m in report.detection if m.detector.startswith("any-of(")]
    progress = next(m for m in report.detection if m.detector == "progress")
    peak = next(m for m in report.detection if m.quantile == 0.9 and m.detector.startswith("peak"))
    assert len(combo) == 1 and combo[0].statement and "union bound" in combo[0].statement
    # it fires wherever either child fires (the same episodes, replayed together)
    either = [
        -1 if a < 0 and b < 0 else min(x for x in (a, b) if x >= 0)
        for a, b in zip(peak.first_fire_steps, progress.first_fire_steps)
    ]
    assert combo[0].first_fire_steps == either
    assert combo[0].fpr <= min(1.0, peak.fpr + progress.fpr) + 1e-12


def test_conformal_thresholds_and_the_progress_switcher_run_through_the_pipeline(
    tmp_path, host
) -> None:
    cfg = PipelineConfig.model_validate(
        {
            "calibrator": {"name": "conformal", "config": {}},
            "switcher": "progress",
            "quantiles": [0.9],
            "grid": {"windows": [10], "n_peaks": [2, 4], "quantile": 0.9},
            "rollouts": {"n_episodes": 60, "n_envs": 10},
            "evaluation": {"sizes": [4], "quantiles": ["none", 0.9], "n_groups": 1,
                           "episodes_per_group": 10, "n_envs": 10, "n_traces": 0},
        }
    )  # fmt: skip
    run = RunDir(tmp_path / "run")
    run.write_config(cfg)
    stage_rollouts(run, cfg)
    assert len(stage_calibrate(run, cfg)) == 1
    th = Thresholds.load(run.thresholds("toy", "toy", 4))
    assert th.calibrator == "conformal" and th.false_alarm is not None
    report = run_sweep(cfg, thresholds_of(run, cfg), run.evaluation, figures=False)
    assert report.complete, report.missing_cells
    assert any(r.mode == "hybrid" for r in report.rows)
    assert not [w for w in report.warnings if w.code == "no-detector-metrics"]
    assert any(m.detector.startswith("progress") for m in report.detection)


def test_the_html_report_opens_with_the_summary_box(evaluated) -> None:
    from safechem_core.pipeline.report import build_report

    run, _ = evaluated
    page = build_report(run).read_text(encoding="utf-8")
    box = page.index("Summary: what could undermine this result")
    assert box < page.index("<h2>Evaluation</h2>")
    assert page.index("Does the shield know when?") > box
    for figure in ("roc__toy__toy__m4.png", "timing__toy__toy__m4.png"):
        assert figure in page
    assert "random trigger M=4" in page  # the baselines are in the main tables


def test_the_generic_grid_equals_the_peak_window_rule_on_its_own(calibrated) -> None:
    from safechem_core.pipeline.calibrate import grid_search
    from safechem_core.pipeline.grid import switcher_grid
    from safechem_core.pipeline.rollouts import load_rollouts

    run, cfg = calibrated
    ro = load_rollouts(run.rollouts("toy", "toy", 4))
    th = Thresholds.load(run.thresholds("toy", "toy", 4))
    theta, comps = th.theta_for(0.9), list(th.components)
    by_rule = grid_search(ro, theta, comps, [4, 10], [1, 2, 8], cfg.grid.min_components)
    cfg4 = cfg.model_copy(
        update={"grid": cfg.grid.model_copy(update={"windows": [4, 10], "n_peaks": [1, 2, 8]})}
    )
    replayed = switcher_grid(cfg4, ro, theta, comps)
    assert [c.model_dump() for c in replayed] == [c.model_dump() for c in by_rule]
    assert len(by_rule) == 5  # n_peaks 8 does not fit a window of 4 (5 steps)
