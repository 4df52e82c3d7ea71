"""The README's "Write a plugin" examples run: one per kind, each registered and passing the kit.

Each block is executed verbatim (its own `check_*` call included), then registered on a test
host like an installed plugin, built by name through `create()` and checked by the kit again:
the registration (factory, config model) is what a user gets, not only the class.
"""

from __future__ import annotations

import types
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from safechem_core.plugins import PluginHost
from safechem_core.schemas import KINDS, EmptyConfig
from safechem_core.testing import (
    ToyTaskEnv,
    check_backup_controller,
    check_calibrator,
    check_estimator,
    check_simulator,
    check_switcher,
)

README = (Path(__file__).resolve().parents[1] / "README.md").read_text()
SECTION = README.split("## Write a plugin")[1].split("\n## ")[0]


def _plugin_blocks() -> list[str]:
    blocks = [b.split("```")[0] for b in SECTION.split("```python\n")[1:]]
    return [b for b in blocks if "def safechem_register" in b]


def _kit(kind: str, make: Callable[[], Any]) -> None:
    if kind == "simulator":
        check_simulator(lambda: make(task="lift", n_envs=2, seed=0))
    elif kind == "backup":
        check_backup_controller(make, lambda: ToyTaskEnv(n_envs=2, seed=0))
    else:
        check = {
            "estimator": check_estimator,
            "calibrator": check_calibrator,
            "switcher": check_switcher,
        }[kind]
        check(make)


def test_the_section_has_one_plugin_block_per_kind() -> None:
    kinds = []
    for block in _plugin_blocks():
        kinds += [k for k in KINDS if f'kind="{k}"' in block]
    assert sorted(kinds) == sorted(KINDS), kinds


@pytest.mark.parametrize("index", range(len(_plugin_blocks())))
def test_a_plugin_block_runs_registers_and_conforms(index: int) -> None:
    block = _plugin_blocks()[index]
    module = types.ModuleType(f"readme_plugin_{index}")
    exec(compile(block, f"README.md (plugin block {index})", "exec"), module.__dict__)
    host = PluginHost(entrypoints=False, builtins=False)
    host.register_plugin(module, name=module.__name__)
    assert not host.problems(), host.problems()
    (reg,) = host.registrations()
    assert reg.status == "ok"
    assert host.config_model(reg.kind, reg.name) is not EmptyConfig  # a config model of its own

    def make(**fields: Any) -> Any:
        return host.create(reg.kind, reg.name, **fields)

    _kit(reg.kind, make)
