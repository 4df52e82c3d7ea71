"""The detector metrics against scikit-learn and plain loops written from their definitions."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sklearn.metrics import roc_auc_score
from sklearn.metrics import roc_curve as sk_roc_curve

from safechem_core.errors import ConfigError
from safechem_core.metrics import (
    auroc,
    failure_events,
    false_alarms_per_minute,
    lead_times,
    paired_difference_ci,
    roc_curve,
    tpr_at_fpr,
    wilson_interval,
)
from safechem_core.progress import last_progress_step, progress_steps

scores_and_labels = st.integers(2, 60).flatmap(
    lambda n: st.tuples(
        st.lists(st.booleans(), min_size=n, max_size=n).filter(lambda y: 0 < sum(y) < len(y)),
        # few distinct values: ties are the hard case (peak counts are integers)
        st.lists(st.integers(0, 6).map(float), min_size=n, max_size=n),
    )
)


@settings(max_examples=150, deadline=None)
@given(scores_and_labels)
def test_auroc_equals_sklearn_with_ties(data) -> None:
    y, s = np.array(data[0]), np.array(data[1])
    assert auroc(y, s) == pytest.approx(roc_auc_score(y, s), abs=1e-12)


@settings(max_examples=150, deadline=None)
@given(scores_and_labels)
def test_roc_curve_equals_sklearn_points(data) -> None:
    y, s = np.array(data[0]), np.array(data[1])
    curve = roc_curve(y, s)
    assert curve is not None
    fpr, tpr, _ = sk_roc_curve(y, s, drop_intermediate=False)
    assert np.allclose(curve.fpr, fpr) and np.allclose(curve.tpr, tpr)


def test_tpr_at_fpr_takes_the_best_point_within_the_budget() -> None:
    y = np.array([1, 1, 1, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0], bool)
    s = np.array([9, 8, 1, 7, 6] + [0] * 15, float)  # one success (6) above a failure (1)
    curve = roc_curve(y, s)
    # plain loop: every threshold, the TPR where the FPR stays within 5 % / 10 %
    best = {0.05: 0.0, 0.10: 0.0}
    for thr in [*sorted(set(s)), np.inf]:
        fired = s >= thr
        tpr, fpr = fired[y].mean(), fired[~y].mean()
        for lim in best:
            if fpr <= lim:
                best[lim] = max(best[lim], tpr)
    assert tpr_at_fpr(curve, 0.05) == pytest.approx(best[0.05]) == 0.75
    assert tpr_at_fpr(curve, 0.10) == pytest.approx(best[0.10])
    assert tpr_at_fpr(None, 0.05) is None
    with pytest.raises(ConfigError):
        tpr_at_fpr(curve, 1.5)


def test_one_class_has_no_roc() -> None:
    assert roc_curve(np.ones(4, bool), np.arange(4.0)) is None
    assert auroc(np.zeros(4, bool), np.arange(4.0)) is None
    with pytest.raises(ConfigError, match="NaN"):
        auroc(np.array([True, False]), np.array([np.nan, 1.0]))


def test_wilson_interval_known_values() -> None:
    # 0 of 10 and 10 of 10: the interval still has width (unlike the normal approximation)
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-4)
    lo, hi = wilson_interval(5, 10)
    assert (lo, hi) == (pytest.approx(0.2366, abs=1e-4), pytest.approx(0.7634, abs=1e-4))
    assert wilson_interval(0, 0) is None
    with pytest.raises(ConfigError):
        wilson_interval(3, 2)


def test_paired_difference_interval_brackets_the_mean() -> None:
    rng = np.random.default_rng(0)
    a = rng.random(200) < 0.8
    b = rng.random(200) < 0.5
    d, ci = paired_difference_ci(a, b)
    assert d == pytest.approx(a.mean() - b.mean())
    assert ci is not None and ci[0] < d < ci[1] and ci[0] > 0.0


def test_progress_ratchet_and_last_progress_step() -> None:
    pot = np.array([1.0, 0.999, 0.99, 0.99, 0.98, 0.985, 0.97, 0.97, 0.968])
    steps = progress_steps(pot, 0.005)
    # plain loop: a step progresses when it is 5 mm below the last progressing step's value
    ref, record = [], pot[0]
    for t, p in enumerate(pot):
        ok = t == 0 or p <= record - 0.005
        record = p if ok else record
        ref.append(ok)
    assert steps.tolist() == ref
    assert last_progress_step(pot, 0.005) == 6


def test_failure_events_lead_times_and_false_alarms() -> None:
    success = [True, False, False, True]
    violation = [False, True, False, False]
    length = [100, 50, 300, 200]
    # the timeout stalls at step 120: its potential falls until then, then stays
    stall = np.concatenate([np.linspace(1.0, 0.4, 121), np.full(179, 0.4)])
    pots = [np.linspace(1, 0, 100), np.ones(50), stall, np.linspace(1, 0, 200)]
    ev = failure_events(success, violation, length, pots, min_progress_m=0.005)
    assert ev.failed.tolist() == [False, True, True, False]
    assert ev.event_step.tolist()[1] == 49 and ev.kind[1] == "violation"
    assert ev.kind[2] == "timeout" and 118 <= ev.event_step[2] <= 120
    first = np.array([-1, 40, 150, 10])
    lt = lead_times(first, ev)
    assert lt.tolist() == [9, int(ev.event_step[2]) - 150]  # the second one fired late (< 0)
    # one false alarm over (100 + 200) steps = 6 s of successful operation -> 10 per minute
    assert false_alarms_per_minute(first, success, length) == pytest.approx(10.0)
    assert false_alarms_per_minute(first, [False] * 4, length) is None
