"""The report's summary box: the shield against its matched random trigger, and the warnings.

Every check is shown, passed or not, so a reader sees at once what could undermine the result:
too few successful calibration rollouts, a chosen cell that fires almost everywhere, a shield
whose backup does the work, a policy whose commands the envelope rejects, a detector no better
than chance, a backup alone that beats the hybrid, a shield no better than a random trigger at
the same intervention rate.
"""

from __future__ import annotations

import json
import re
from collections import Counter
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ..metrics import paired_difference_ci
from ..shield import ENVELOPE_FAULT
from .config import CellResult, DetectorMetrics, ReportWarning, RowSummary, TriggerComparison

#: the paper fits θ on successful rollouts; fewer than this many make the quantiles guesswork
MIN_CALIBRATION_SUCCESSES = 20
#: chosen-cell false-alarm rate on test above this undermines "it fires when it must"
MAX_FALSE_ALARM_RATE = 0.2
#: interventions at or above this: the backup, not the policy, does the work
MAX_INTERVENTION_RATE = 0.8
#: an AUROC below this (or an interval that reaches 0.5) is not a usable detector
MIN_AUROC = 0.7
#: an AUROC on fewer failed test episodes than this ranks a handful of episodes: not judged
MIN_FAILED_FOR_AUROC = 5
#: a chosen cell whose F1 is within this of firing on every episode shows the class balance
FIRE_ALWAYS_MARGIN = 0.05
#: hybrid episodes handed over because the envelope rejected a learned command, above this
#: share: the policy's commands break the robot's limits, and those hand-overs are not the
#: detector's (MuJoCo lift without the velocity inputs: 61 %, docs/results/cpu_recipe_novel/)
MAX_ENVELOPE_FAULT_RATE = 0.05
#: a Shield fault that is the envelope rejecting the learned command, with its limit and joint
_ENVELOPE_FAULT = re.compile(rf"^{re.escape(ENVELOPE_FAULT)} \((\w+) limit:(?: joint (\d+))?")


def _where(sim: str, task: str, size: Any, q: Any = None) -> str:
    """A check's `where`: 'sim/task M=k', with ' θq' for a row that has a quantile."""
    return f"{sim}/{task} M={size}" + ("" if q is None else f" θ{float(q):.2f}")


def trigger_comparisons(cells: list[CellResult]) -> list[TriggerComparison]:
    """Each hybrid row against its random row, paired over the same seeds (all groups)."""
    by_key: dict[tuple[Any, ...], dict[str, list[CellResult]]] = {}
    for c in cells:
        if c.mode in ("hybrid", "random"):
            key = (c.simulator, c.task, c.size, c.quantile)
            by_key.setdefault(key, {"hybrid": [], "random": []})[c.mode].append(c)
    out = []
    for (sim, task, size, q), pair in sorted(by_key.items(), key=str):
        h = {(c.group, s): i for c in pair["hybrid"] for i, s in enumerate(c.seeds)}
        rows = []
        for r in pair["random"]:
            hc = next((c for c in pair["hybrid"] if c.group == r.group), None)
            if hc is None:
                continue
            for j, seed in enumerate(r.seeds):
                i = h.get((r.group, seed))
                if i is None:
                    continue
                rows.append(
                    (
                        hc.success[i],
                        r.success[j],
                        hc.violation_kind[i] is not None,
                        r.violation_kind[j] is not None,
                        hc.switched[i],
                        r.switched[j],
                    )
                )
        if not rows:
            continue
        a = np.asarray(rows, dtype=float)
        d, ci = paired_difference_ci(a[:, 0], a[:, 1], seed=0)
        dv, civ = paired_difference_ci(a[:, 2], a[:, 3], seed=1)
        verdict: Literal["better", "worse", "indistinguishable"] = "indistinguishable"
        if ci is not None and ci[0] > 0:
            verdict = "better"
        elif ci is not None and ci[1] < 0:
            verdict = "worse"
        out.append(
            TriggerComparison(
                simulator=str(sim),
                task=str(task),
                size=int(size or 0),
                quantile=float(q),
                n_episodes=len(rows),
                shield_success=float(a[:, 0].mean()),
                random_success=float(a[:, 1].mean()),
                success_diff=d,
                success_diff_ci=list(ci) if ci else None,
                shield_violation=float(a[:, 2].mean()),
                random_violation=float(a[:, 3].mean()),
                violation_diff=dv,
                violation_diff_ci=list(civ) if civ else None,
                shield_intervention=float(a[:, 4].mean()),
                random_intervention=float(a[:, 5].mean()),
                verdict=verdict,
            )
        )
    return out


def _pts(x: float) -> str:
    return f"{100 * x:+.1f}"


def headline(comparisons: list[TriggerComparison]) -> str:
    """One sentence: does the shield beat the random trigger at equal intervention?"""
    if not comparisons:
        return "No hybrid row has a matched random trigger: the shield was not tested against one."
    better = [c for c in comparisons if c.verdict == "better"]
    best = max(comparisons, key=lambda c: c.success_diff)
    ci = best.success_diff_ci
    ci_txt = f" [{_pts(ci[0])}, {_pts(ci[1])}]" if ci else ""
    return (
        f"The shield beats the random trigger matched to its intervention rate in "
        f"{len(better)} of {len(comparisons)} hybrid rows (success difference's 95 % interval "
        f"above zero); the largest difference is {best.simulator}/{best.task} M={best.size} "
        f"θ{best.quantile:.2f}: {_pts(best.success_diff)} points{ci_txt} "
        f"({100 * best.shield_success:.1f} % vs {100 * best.random_success:.1f} %, "
        f"interventions {100 * best.shield_intervention:.0f} % vs "
        f"{100 * best.random_intervention:.0f} %, n = {best.n_episodes})."
    )


def _calibration(th_path: Path) -> dict[str, Any] | None:
    cal = th_path.parent / "calibration.json"
    data: dict[str, Any] = json.loads(cal.read_text(encoding="utf-8")) if cal.exists() else {}
    return data or None


def calibration_checks(thresholds: dict[tuple[str, str, int], Path]) -> list[ReportWarning]:
    """How many successful rollouts each θ was fitted on, and on what."""
    out = []
    for (sim, task, k), path in sorted(thresholds.items()):
        info = _calibration(path)
        if info is None:
            continue
        where = _where(sim, task, k)
        n_ok = int(info.get("n_success", 0))
        src = info.get("nominal_source", "rollouts")
        ok = src == "rollouts" and n_ok >= MIN_CALIBRATION_SUCCESSES
        msg = f"θ fitted on {n_ok} successful rollouts of {info.get('n_episodes')}"
        if src != "rollouts":
            msg += f"; too few, so on {info.get('n_nominal_demos')} demonstrations instead"
        if not ok:
            msg += (
                " (the paper's procedure fits θ on successful rollouts; want ≥ "
                f"{MIN_CALIBRATION_SUCCESSES})"
            )
        out.append(ReportWarning(code="calibration-successes", ok=ok, message=msg, where=where))
    return out


def checked_quantiles(detection: list[DetectorMetrics], grid_q: float) -> dict[Any, float]:
    """The θ each (simulator, task, size) is checked at: the grid's quantile where the sweep
    evaluated it, else the evaluated one nearest to it (ties: the higher). A sweep run without
    the grid's quantile (``--quantiles none,0.95`` with the grid at 0.90) is still checked."""
    evaluated: dict[Any, set[float]] = {}
    for m in detection:
        if m.shipped and m.quantile is not None:
            evaluated.setdefault((m.simulator, m.task, m.size), set()).add(float(m.quantile))
    return {k: min(qs, key=lambda q: (abs(q - grid_q), -q)) for k, qs in evaluated.items()}


def detector_checks(detection: list[DetectorMetrics], grid_q: float) -> list[ReportWarning]:
    """False alarms, AUROC and the fire-always margin of each shipped detector at the θ of
    `checked_quantiles` (θ_grid wherever the sweep evaluated it)."""
    out = []
    at = checked_quantiles(detection, grid_q)
    for m in detection:
        q = at.get((m.simulator, m.task, m.size))
        if not (m.shipped and q is not None and m.quantile == q):
            continue
        where = _where(m.simulator, m.task, m.size, q)
        if m.fpr is not None:
            ok = m.fpr <= MAX_FALSE_ALARM_RATE
            out.append(
                ReportWarning(
                    code="false-alarms",
                    ok=ok,
                    where=where,
                    message=f"chosen cell fires on {100 * m.fpr:.0f} % of the successful test "
                    f"episodes ({m.n_success}); want ≤ {100 * MAX_FALSE_ALARM_RATE:.0f} %",
                )
            )
        if m.auroc is not None:
            lo = m.auroc_ci[0] if m.auroc_ci else None
            few = m.n_failed < MIN_FAILED_FOR_AUROC
            ok = m.auroc >= MIN_AUROC and (lo is None or lo > 0.5) and not few
            ci = f" [{m.auroc_ci[0]:.2f}, {m.auroc_ci[1]:.2f}]" if m.auroc_ci else ""
            want = f"want ≥ {MIN_AUROC} and above 0.5"
            if few:
                want = f"too few failures to judge it (want ≥ {MIN_FAILED_FOR_AUROC})"
            out.append(
                ReportWarning(
                    code="auroc",
                    ok=ok,
                    where=where,
                    message=f"episode-level AUROC {m.auroc:.2f}{ci} on {m.n_failed} failed / "
                    f"{m.n_success} successful test episodes; {want}",
                )
            )
        else:
            out.append(
                ReportWarning(
                    code="auroc",
                    ok=False,
                    where=where,
                    message=f"no AUROC: the test episodes have one class only ({m.n_failed} "
                    f"failed / {m.n_success} successful)",
                )
            )
        if m.f1 is not None and m.f1_fire_always is not None:
            ok = m.f1 > m.f1_fire_always + FIRE_ALWAYS_MARGIN
            out.append(
                ReportWarning(
                    code="fire-always",
                    ok=ok,
                    where=where,
                    message=f"test F1 {m.f1:.3f} against {m.f1_fire_always:.3f} for firing on "
                    f"every episode (calibration F1 {m.calibration_f1 or float('nan'):.3f}); "
                    f"want a margin > {FIRE_ALWAYS_MARGIN}",
                )
            )
    return out


def envelope_checks(cells: list[CellResult]) -> list[ReportWarning]:
    """Per hybrid row: the share of episodes the envelope handed to the backup (the learned
    command outside the robot's limits), with the limit and joint seen most often."""
    rows: dict[tuple[str, str, int | None, Any], list[CellResult]] = {}
    for c in cells:
        if c.mode == "hybrid":
            rows.setdefault((c.simulator, c.task, c.size, c.quantile), []).append(c)
    out = []
    for (sim, task, size, q), group in sorted(rows.items(), key=lambda kv: str(kv[0])):
        faults = [m for c in group for f in c.fault if f and (m := _ENVELOPE_FAULT.match(f))]
        n = sum(c.n_episodes for c in group)
        rate = len(faults) / n if n else 0.0
        common = Counter(
            f"{m.group(1)} limit" + (f" on joint {m.group(2)}" if m.group(2) else "")
            for m in faults
        )
        most = f", most often the {common.most_common(1)[0][0]}" if faults else ""
        out.append(
            ReportWarning(
                code="envelope",
                ok=rate <= MAX_ENVELOPE_FAULT_RATE,
                where=_where(sim, task, size, q or 0),
                message=f"the envelope rejected a learned command in {len(faults)} of {n} "
                f"episodes ({100 * rate:.1f} %{most})"
                + (
                    "; those hand-overs are the policy's commands breaking the robot's limits, "
                    "not the detector's"
                    if faults
                    else ""
                )
                + f"; want ≤ {100 * MAX_ENVELOPE_FAULT_RATE:.0f} %",
            )
        )
    return out


def outcome_checks(
    rows: list[RowSummary], comparisons: list[TriggerComparison]
) -> list[ReportWarning]:
    """Interventions, backup-only against the hybrid, and the random-trigger verdicts."""
    out = []
    backup = {(r.simulator, r.task): r for r in rows if r.mode == "backup"}
    for r in rows:
        if r.mode != "hybrid" or r.intervention_rate.mean is None:
            continue
        where = _where(r.simulator, r.task, r.size, r.quantile or 0)
        iv = r.intervention_rate.mean
        out.append(
            ReportWarning(
                code="interventions",
                ok=iv < MAX_INTERVENTION_RATE,
                where=where,
                message=f"the backup took over in {100 * iv:.0f} % of the episodes; at ≥ "
                f"{100 * MAX_INTERVENTION_RATE:.0f} % the backup, not the policy, does the work",
            )
        )
        b = backup.get((r.simulator, r.task))
        if b is not None and b.success_rate.mean is not None and r.success_rate.mean is not None:
            worse = b.success_rate.mean > r.success_rate.mean
            out.append(
                ReportWarning(
                    code="backup-only",
                    ok=not worse,
                    where=where,
                    message=f"backup alone {100 * b.success_rate.mean:.1f} % vs hybrid "
                    f"{100 * r.success_rate.mean:.1f} % success"
                    + ("; the backup alone beats the shield" if worse else ""),
                )
            )
    for c in comparisons:
        ci = c.success_diff_ci
        out.append(
            ReportWarning(
                code="random-trigger",
                ok=c.verdict == "better",
                where=_where(c.simulator, c.task, c.size, c.quantile),
                message=f"shield vs matched random trigger: {_pts(c.success_diff)} points "
                + (f"[{_pts(ci[0])}, {_pts(ci[1])}] " if ci else "")
                + f"success ({c.verdict}; interventions {100 * c.shield_intervention:.0f} % vs "
                f"{100 * c.random_intervention:.0f} %)",
            )
        )
    return out
