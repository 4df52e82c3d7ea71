"""The summary's detector checks find their θ even when the sweep did not evaluate the grid's."""

from __future__ import annotations

from typing import Any

from safechem_core.pipeline.config import DetectorMetrics
from safechem_core.pipeline.summary import checked_quantiles, detector_checks


def _row(quantile: float | None, **kw: Any) -> DetectorMetrics:
    fields: dict[str, Any] = {
        "simulator": "mujoco", "task": "pick_place", "size": 5, "quantile": quantile,
        "detector": "peak-window", "score": "peak", "shipped": True, "n_test": 150,
        "n_failed": 0, "n_success": 150, "auroc": None, "fpr": 0.247, "fire_rate": 0.247,
    }  # fmt: skip
    return DetectorMetrics(**{**fields, **kw})


def test_a_sweep_without_the_grids_quantile_is_checked_at_the_nearest_one() -> None:
    # the new cpu preset's pick_place run: --quantiles none,0.95 with the grid at 0.90
    rows = [_row(0.95), _row(None, detector="progress")]
    checks = {w.code: w for w in detector_checks(rows, 0.9)}
    assert checks["false-alarms"].where == "mujoco/pick_place M=5 θ0.95"
    assert not checks["false-alarms"].ok  # 25 % of the successes, over the 20 % bound
    assert not checks["auroc"].ok and "one class only" in checks["auroc"].message


def test_the_grids_quantile_wins_where_it_was_evaluated_and_ties_go_higher() -> None:
    rows = [_row(0.9), _row(0.95), _row(0.99)]
    assert checked_quantiles(rows, 0.9) == {("mujoco", "pick_place", 5): 0.9}
    assert checked_quantiles([_row(0.85), _row(0.95)], 0.9) == {("mujoco", "pick_place", 5): 0.95}
    assert len([w for w in detector_checks(rows, 0.9) if w.code == "false-alarms"]) == 1
    assert checked_quantiles([_row(0.95, shipped=False)], 0.9) == {}  # variants are not checked


def test_an_auroc_on_one_failure_is_not_passed() -> None:
    one = _row(0.95, n_failed=1, n_success=149, auroc=0.91, auroc_ci=[0.88, 0.94], fpr=0.17)
    (auroc,) = [w for w in detector_checks([one], 0.9) if w.code == "auroc"]
    assert not auroc.ok and "too few failures" in auroc.message
    enough = _row(0.95, n_failed=20, n_success=130, auroc=0.91, auroc_ci=[0.85, 0.96])
    (auroc,) = [w for w in detector_checks([enough], 0.9) if w.code == "auroc"]
    assert auroc.ok
