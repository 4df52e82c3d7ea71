"""The pipeline records' ``threshold`` renamed ``quantile`` (it is the quantile level q of a
sweep row, e.g. 0.95, or ``"none"``), and the sweep's ``thresholds`` list ``quantiles``.

The old keys are in every run made before the rename (``config.json``'s
``evaluation.thresholds``, ``evaluation/cells/*.json``, ``evaluation/report.json``): they
still load, the JSON Schemas list them as deprecated, and the old attribute names read the
new ones with a `DeprecationWarning`. The hashes a rerun finds its work by are computed from
the old spelling (`config.pipeline_hash`, `evaluate.spec_hash`), so they did not move.
"""

from __future__ import annotations

from typing import Any

from ..schema_base import RenamedField, old_spelling, renamed_key

#: (old, new) names of a row's field and of the sweep's list
ROW_KEY = ("threshold", "quantile")
LIST_KEY = ("thresholds", "quantiles")


class QuantileRow(RenamedField):
    """Base of the records with a `quantile` field that was called ``threshold``."""

    RENAMED = ROW_KEY

    @property
    def threshold(self) -> Any:
        """Deprecated: the old name of `quantile`."""
        return self._old_name()


class QuantileList(RenamedField):
    """Base of the records with a `quantiles` list of the sweep that was called
    ``thresholds``."""

    RENAMED = LIST_KEY

    @property
    def thresholds(self) -> Any:
        """Deprecated: the old name of `quantiles`."""
        return self._old_name()


def current_names(data: Any) -> Any:
    """A `PipelineConfig` mapping (read from a file) with ``evaluation.thresholds`` moved to
    ``evaluation.quantiles``, so flags and ``--set`` given after it override one key (and an
    old run's ``config.json`` compares equal to its settings)."""
    ev = data.get("evaluation") if isinstance(data, dict) else None
    if isinstance(ev, dict):
        data = {**data, "evaluation": renamed_key(ev, *LIST_KEY, "EvaluationSettings")}
    return data


def legacy_names(dump: dict[str, Any]) -> dict[str, Any]:
    """A `PipelineConfig` dump with ``evaluation.quantiles`` under its old name (for hashes)."""
    return {**dump, "evaluation": old_spelling(dump["evaluation"], *LIST_KEY)}
