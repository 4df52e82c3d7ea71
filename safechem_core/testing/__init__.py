"""The conformance kit: run it on your plugin in your own CI.

    from safechem_core.testing import check_switcher
    check_switcher(lambda: MySwitcher())

Each `check_*` runs small checks and raises `safechem_core.errors.ConformanceError` with a
message saying what to fix. Reference doubles (`ToyTaskEnv`, `ToyEstimator`, `ToyBackup`) let
the whole Shield loop run without a physics engine.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "check_simulator": "safechem_core.testing.simulator",
    "check_estimator": "safechem_core.testing.estimator",
    "check_calibrator": "safechem_core.testing.calibrator",
    "check_switcher": "safechem_core.testing.switcher",
    "check_backup_controller": "safechem_core.testing.backup",
    "ToyTaskEnv": "safechem_core.testing.doubles",
    "ToyEstimator": "safechem_core.testing.doubles",
    "ToyBackup": "safechem_core.testing.doubles",
}


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'safechem_core.testing' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)


__all__ = sorted(_EXPORTS)
