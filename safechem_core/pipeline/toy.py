"""``toy-risky`` now lives in `safechem_core.toy.risky` (the core registers it); this path stays
importable for existing code."""

from __future__ import annotations

from ..toy.risky import RiskyToyConfig, RiskyToyEstimator

__all__ = ["RiskyToyConfig", "RiskyToyEstimator"]
