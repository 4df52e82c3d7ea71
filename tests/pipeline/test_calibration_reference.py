"""The calibration table and thresholds against an independent recomputation from raw arrays."""

from __future__ import annotations

import csv
import json

import h5py
import numpy as np
import pytest
from scipy.optimize import brentq
from scipy.stats import gaussian_kde

from safechem_core.pipeline.calibrate import calibrate_rollouts
from safechem_core.pipeline.config import PipelineConfig
from safechem_core.pipeline.rollouts import collect_rollouts


def _kde_quantile(values: np.ndarray, q: float) -> float:
    kde = gaussian_kde(values)  # Scott's bandwidth
    h = float(np.sqrt(kde.covariance[0, 0]))
    lo, hi = values.min() - 10 * h, values.max() + 10 * h
    return brentq(lambda v: kde.integrate_box_1d(-np.inf, v) - q, lo, hi, xtol=1e-16)


def _first_switch(s: np.ndarray, theta: np.ndarray, w: int, k: int, m: int) -> int:
    """The paper's rule, plainly: D[i,t] = #{j in [t-w, t]: s[j,i] >= theta[i]} >= k; switch
    at the first t where at least m components are flagged."""
    for t in range(s.shape[0]):
        flagged = 0
        for i in range(s.shape[1]):
            count = sum(1 for j in range(max(0, t - w), t + 1) if s[j, i] >= theta[i])
            flagged += count >= k
        if flagged >= m:
            return t
    return -1


@pytest.mark.usefixtures("host")
def test_thresholds_and_grid_match_a_plain_recomputation(tmp_path) -> None:
    cfg = PipelineConfig(
        rollouts={"n_episodes": 40, "n_envs": 8}, grid={"windows": [8, 10], "n_peaks": [1, 3, 6, 9]}
    )
    path = collect_rollouts(cfg, "toy", "toy", 5, tmp_path / "ro.hdf5")
    rep = calibrate_rollouts(cfg, path, tmp_path / "cal", figure=False)

    with h5py.File(path, "r") as fh:
        eps = [fh["data"][f"demo_{i}"] for i in range(40)]
        sig = [np.asarray(g["sigma2"][()])[:, :7] for g in eps]
        ok = [bool(g.attrs["success"]) for g in eps]
        length = [int(g.attrs["length"]) for g in eps]
    th = json.loads((tmp_path / "cal" / "thresholds.json").read_text())
    for i in range(7):
        v = np.concatenate([s[:, i] for s, good in zip(sig, ok) if good])
        v = v[v > 0]
        for r, q in enumerate((0.90, 0.95, 0.99)):
            assert th["theta"][r][i] == pytest.approx(_kde_quantile(v, q), rel=1e-6)
    theta = np.array(th["theta"][0])
    with open(tmp_path / "cal" / "grid.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 8
    best = None
    for row in rows:
        w, k = int(row["window"]), int(row["n_peaks"])
        first = [_first_switch(s, theta, w, k, 3) for s in sig]
        tp = sum(f >= 0 and not g for f, g in zip(first, ok))
        fp = sum(f >= 0 and g for f, g in zip(first, ok))
        fn = sum(f < 0 and not g for f, g in zip(first, ok))
        f1 = 2 * tp / (2 * tp + fp + fn) if tp + fp + fn else 0.0
        assert float(row["F1"]) == pytest.approx(f1)
        assert float(row["detection_rate"]) == pytest.approx(tp / (tp + fn))
        assert float(row["false_alarm_rate"]) == pytest.approx(fp / sum(ok))
        leads = [n - 1 - f for f, g, n in zip(first, ok, length) if f >= 0 and not g]
        if leads:
            assert float(row["lead_time_steps"]) == pytest.approx(np.mean(leads))
        if best is None or f1 > best[0] + 1e-12:
            best = (f1, w, k)
    assert rep.chosen_f1 == pytest.approx(best[0])
    assert (th["window"], th["n_peaks"]) == (rep.window, rep.n_peaks)
    assert th["estimator_key"].endswith("+members=5")
    assert rep.n_failed > 0 and rep.n_success > 0
