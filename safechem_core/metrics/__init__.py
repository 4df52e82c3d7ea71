"""Detector metrics (numpy only): ROC / AUROC, rates with intervals, lead times, false alarms.

The definitions follow the failure-monitoring literature (FAIL-Detect, FIPER): episodes are the
unit; a detector's episode score is the highest value its per-step statistic reached; "positive"
means the episode failed. `roc`, `intervals` and `events` are the building blocks,
`safechem_core.pipeline.detection` applies them to a run's held-out rollouts.
"""

from __future__ import annotations

from .events import FailureEvents, failure_events, false_alarms_per_minute, lead_times
from .intervals import bootstrap_ci, paired_difference_ci, wilson_interval
from .roc import RocCurve, auroc, roc_curve, tpr_at_fpr

__all__ = [
    "FailureEvents",
    "RocCurve",
    "auroc",
    "bootstrap_ci",
    "failure_events",
    "false_alarms_per_minute",
    "lead_times",
    "paired_difference_ci",
    "roc_curve",
    "tpr_at_fpr",
    "wilson_interval",
]
