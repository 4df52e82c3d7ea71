"""The summary's checks: the detector ones find their θ even when the sweep did not evaluate the
grid's; the envelope one says when the policy's own commands caused the hand-overs."""

from __future__ import annotations

from typing import Any

from safechem_core.pipeline.config import CellResult, DetectorMetrics
from safechem_core.pipeline.summary import checked_quantiles, detector_checks, envelope_checks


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


def _cell(group: int, faults: list[str | None], mode: str = "hybrid") -> CellResult:
    n = len(faults)
    return CellResult(
        cell_id=f"c{group}{mode}", config_hash="h", simulator="mujoco", task="lift", mode=mode,
        size=5, quantile=0.95 if mode == "hybrid" else "none", group=group, seeds=list(range(n)),
        n_episodes=n, success=[True] * n, violation_kind=[None] * n,
        switched=[f is not None for f in faults], switch_step=[60 if f else -1 for f in faults],
        length=[150] * n, fault=faults,
    )  # fmt: skip


def _envelope(kind: str, joint: int) -> str:
    return (f"envelope: learned command outside the envelope ({kind} limit: joint {joint} "
            "target 0.2137 rad outside [0.1077, 0.2125] rad)")  # fmt: skip


def test_the_envelope_check_counts_the_learned_commands_it_rejected_over_all_groups() -> None:
    # MuJoCo lift without the velocity inputs: 91 of 150 hybrid episodes
    g0 = [_envelope("velocity", 2)] * 3 + [_envelope("acceleration", 5)] + [None] * 6
    g1 = [_envelope("velocity", 2)] * 2 + ["estimator: raised ValueError"] + [None] * 7
    ensemble = _cell(0, [_envelope("velocity", 1)] * 10, mode="ensemble")  # not a hybrid row
    (check,) = envelope_checks([_cell(0, g0), _cell(1, g1), ensemble])
    assert check.code == "envelope" and not check.ok
    assert check.where == "mujoco/lift M=5 θ0.95"
    assert "6 of 20 episodes (30.0 %" in check.message  # the estimator's fault is not counted
    assert "velocity limit on joint 2" in check.message


def test_a_hybrid_row_whose_commands_stay_inside_passes_the_envelope_check() -> None:
    one = [_envelope("velocity", 4)] + [None] * 19  # 1 of 20: 5 %, at the bound
    (check,) = envelope_checks([_cell(0, one)])
    assert check.ok and "1 of 20 episodes (5.0 %" in check.message
    (clean,) = envelope_checks([_cell(0, [None] * 20)])
    assert clean.ok and "0 of 20" in clean.message
