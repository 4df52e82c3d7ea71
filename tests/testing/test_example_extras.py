"""examples/third-party-plugins stays working: its plugin module, registered from the source tree
(no pip install), builds both components by name and they pass the kit."""

from __future__ import annotations

import importlib
from pathlib import Path

import pytest

from safechem_core.errors import ConfigError
from safechem_core.plugins import PluginHost
from safechem_core.testing import check_calibrator, check_switcher

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "third-party-plugins"


def test_the_example_plugin_registers_conforming_components(monkeypatch) -> None:
    monkeypatch.syspath_prepend(str(EXAMPLE))
    plugin = importlib.import_module("safechem_extras.plugin")
    host = PluginHost(entrypoints=False, builtins=False)
    host.register_plugin(plugin, name="extras-from-source")
    assert not host.problems(), host.problems()
    assert host.available() == {
        "simulator": [], "estimator": [], "calibrator": ["split-quantile"],
        "switcher": ["hysteresis"], "backup": [],
    }  # fmt: skip
    check_calibrator(lambda: host.create("calibrator", "split-quantile"))
    check_switcher(lambda: host.create("switcher", "hysteresis", latch=False, exit_steps=2))
    with pytest.raises(ConfigError, match="enter_steps"):
        host.create("switcher", "hysteresis", enter_steps=0)  # the config model's bound
