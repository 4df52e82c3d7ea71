"""The plugin host: registration validation, guarded loading, create/available."""

from __future__ import annotations

import subprocess
import sys

import pytest

import safechem_core
from safechem_core.errors import ConfigError, DependencyNotInstalled, UnknownComponentError
from safechem_core.hookspecs import hookimpl
from safechem_core.plugins import PluginHost
from safechem_core.schemas import StrictModel


class GainConfig(StrictModel):
    gain: float = 1.0


class Thing:
    def __init__(self, cfg: GainConfig) -> None:
        self.cfg = cfg


class GoodPlugin:
    @hookimpl
    def safechem_register(self, register):  # type: ignore[no-untyped-def]
        register(kind="backup", name="thing", factory=Thing, config=GainConfig)
        register(
            kind="backup",
            name="lazy",
            factory="no_such_module_xyz:Thing",
            hint="pip install no-such-module",
        )


class BadPlugin:
    @hookimpl
    def safechem_register(self, register):  # type: ignore[no-untyped-def]
        register(kind="teleporter", name="beam", factory=Thing)  # unknown kind
        register(kind="backup", name="Bad Name", factory=Thing)
        register(kind="backup", name="thing", factory=Thing)  # duplicate of GoodPlugin's


class RaisingPlugin:
    @hookimpl
    def safechem_register(self, register):  # type: ignore[no-untyped-def]
        raise RuntimeError("boom")


def test_create_validates_config_and_builds(host: PluginHost) -> None:
    host.register_plugin(GoodPlugin(), name="good")
    thing = safechem_core.create("backup", "thing", gain=2.5)
    assert isinstance(thing, Thing) and thing.cfg.gain == 2.5
    with pytest.raises(ConfigError, match=r"field 'gian'.*Fix: remove it or use one of \['gain'\]"):
        safechem_core.create("backup", "thing", gian=2.5)
    with pytest.raises(ConfigError, match="field 'gain' = 'fast'"):
        safechem_core.create("backup", "thing", gain="fast")


def test_unknown_name_lists_known(host: PluginHost) -> None:
    host.register_plugin(GoodPlugin(), name="good")
    with pytest.raises(
        UnknownComponentError, match=r"no backup named 'nope'.*\['lazy', 'thing', 'toy'\]"
    ):
        safechem_core.create("backup", "nope")
    with pytest.raises(UnknownComponentError, match="unknown kind 'robot'"):
        safechem_core.available("robot")


def test_lazy_factory_missing_dependency_names_the_fix(host: PluginHost) -> None:
    host.register_plugin(GoodPlugin(), name="good")
    with pytest.raises(DependencyNotInstalled, match="pip install no-such-module"):
        safechem_core.create("backup", "lazy")


def test_invalid_registrations_are_listed_and_do_not_break_others(host: PluginHost) -> None:
    host.register_plugin(GoodPlugin(), name="good")
    host.register_plugin(BadPlugin(), name="bad")
    host.register_plugin(RaisingPlugin(), name="raising")
    rows = host.registrations()
    errors = {(r.plugin, r.name): r.error for r in rows if r.status == "error"}
    assert "unknown kind 'teleporter'" in errors[("bad", "beam")]
    assert "invalid name" in errors[("bad", "Bad Name")]
    # two plugins registering one name: both listed, the bare name refused, either pickable
    assert (
        "registered by plugin 'good' (no distribution) and plugin 'bad'" in errors[("bad", "thing")]
    )
    assert ("good", "thing") in errors
    assert "RuntimeError: boom" in errors[("raising", "raising")]
    assert {"thing@good", "thing@bad"} <= set(host.available("backup"))
    assert isinstance(host.create("backup", "thing@good"), Thing)


def test_unregister_removes_components(host: PluginHost) -> None:
    host.register_plugin(GoodPlugin(), name="good")
    assert "thing" in host.available("backup")
    host.unregister_plugin("good")
    assert "thing" not in host.available("backup")


def test_builtins_register_core_components(host: PluginHost) -> None:
    avail = host.available()
    assert "kde" in avail["calibrator"]
    assert "peak-window" in avail["switcher"]
    rows = {(r.kind, r.name): r for r in host.registrations()}
    assert rows[("calibrator", "kde")].plugin == "core"


def test_allow_and_deny_lists() -> None:
    assert "kde" not in PluginHost(env={"SAFECHEM_DISABLE_PLUGINS": "core"}).available("calibrator")
    assert "kde" not in PluginHost(env={"SAFECHEM_PLUGINS": "mujoco"}).available("calibrator")
    assert "kde" in PluginHost(env={"SAFECHEM_PLUGINS": "core, mujoco"}).available("calibrator")


def test_import_is_light() -> None:
    heavy = ("torch", "mujoco", "pybullet", "casadi", "matplotlib", "gymnasium")
    code = (
        "import sys, safechem_core; safechem_core.available();"
        f"print([m for m in {heavy!r} if m in sys.modules])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout
