"""The registry's rules: built-in names cannot be shadowed, a name two plugins register is
refused bare and picked as name@distribution, misspelled / unmarked hooks are reported, and
`plugins --check` exits non-zero on any of it (in process and with installed distributions)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from safechem_core.errors import PluginError, UnknownComponentError
from safechem_core.hookspecs import hookimpl
from safechem_core.plugins import PluginHost
from safechem_core.schemas import StrictModel, SwitcherConfig


class Fake:
    def __init__(self, cfg: StrictModel) -> None:
        self.cfg = cfg


class Shadow:
    @hookimpl
    def safechem_register(self, register):  # type: ignore[no-untyped-def]
        register(kind="switcher", name="peak-window", factory=Fake, config=SwitcherConfig)


class EchoA:
    @hookimpl
    def safechem_register(self, register):  # type: ignore[no-untyped-def]
        register(kind="switcher", name="echo", factory=Fake)


class EchoB(EchoA):
    pass


class Misspelt:
    @hookimpl
    def safechem_registr(self, register):  # type: ignore[no-untyped-def]
        register(kind="switcher", name="never", factory=Fake)


class Unmarked:
    def safechem_register(self, register):  # type: ignore[no-untyped-def]
        register(kind="switcher", name="never", factory=Fake)


class WrongArgs:
    @hookimpl
    def safechem_register(self, regster):  # type: ignore[no-untyped-def]
        pass


def test_builtin_name_cannot_be_shadowed_in_any_order() -> None:
    host = PluginHost(entrypoints=False, builtins=False)
    host.register_plugin(Shadow(), name="aaa")  # before the core, as an entry point sorting first
    import safechem_core.builtin as core

    host.register_plugin(core, name="core")
    sw = host.create("switcher", "peak-window")
    assert type(sw).__name__ == "PeakWindowSwitcher"
    (row,) = [r for r in host.problems() if r.plugin == "aaa"]
    assert "built-in of the SDK" in str(row.error) and "ignored" in str(row.error)
    assert "rename" in str(row.hint)
    # even asking for the shadow by name gives it, explicitly, never silently
    assert isinstance(host.create("switcher", "peak-window@aaa"), Fake)


def test_two_plugins_one_name_is_an_error_naming_both(host: PluginHost) -> None:
    host.register_plugin(EchoA(), name="echo-a", distribution="dist-a", version="1.0")
    host.register_plugin(EchoB(), name="echo-b", distribution="dist-b", version="2.0")
    with pytest.raises(PluginError, match=r"(?s)dist-a 1.0.*dist-b 2.0.*'echo@dist-a'"):
        host.create("switcher", "echo")
    assert isinstance(host.create("switcher", "echo@dist-b"), Fake)
    assert isinstance(host.create("switcher", "echo@DIST_A"), Fake)  # PEP 503 spelling
    assert isinstance(host.create("switcher", "echo@echo-a"), Fake)  # or the plugin's name
    assert {"echo@dist-a", "echo@dist-b"} <= set(host.available("switcher"))
    assert "echo" not in host.available("switcher")
    with pytest.raises(UnknownComponentError, match=r"named 'dist-c'.*'echo@dist-a'"):
        host.create("switcher", "echo@dist-c")
    assert {r.plugin for r in host.problems()} == {"echo-a", "echo-b"}
    host.unregister_plugin("echo-b")
    assert isinstance(host.create("switcher", "echo"), Fake)  # unique again
    assert host.problems() == []


def test_two_plugins_of_one_distribution_are_picked_by_plugin_name(host: PluginHost) -> None:
    host.register_plugin(EchoA(), name="echo-a", distribution="same-dist")
    host.register_plugin(EchoB(), name="echo-b", distribution="same-dist")
    assert {"echo@echo-a", "echo@echo-b"} <= set(host.available("switcher"))
    with pytest.raises(PluginError, match="'echo@echo-a'"):
        host.create("switcher", "echo")
    assert isinstance(host.create("switcher", "echo@echo-b"), Fake)


def test_misspelled_and_unmarked_hooks_are_reported(host: PluginHost) -> None:
    host.register_plugin(Misspelt(), name="typo")
    host.register_plugin(Unmarked(), name="nomark")
    rows = {r.plugin: r for r in host.problems()}
    assert "'safechem_registr' is not a hook" in str(rows["typo"].error)
    assert "rename it 'safechem_register'" in str(rows["typo"].hint)
    assert "not marked @hookimpl" in str(rows["nomark"].error)
    assert "hookimpl" in str(rows["nomark"].hint)
    wrong = r"(?s)plugin 'args'.*regster.*safechem_register\(register\)"
    with pytest.raises(PluginError, match=wrong):
        host.register_plugin(WrongArgs(), name="args")


def _package(root: Path, dist: str, module: str, body: str, ep_name: str | None = None) -> Path:
    pkg = root / dist
    (pkg / module).mkdir(parents=True)
    (pkg / module / "__init__.py").write_text(textwrap.dedent(body))
    (pkg / "pyproject.toml").write_text(
        textwrap.dedent(f"""
        [build-system]
        requires = ["setuptools>=68"]
        build-backend = "setuptools.build_meta"

        [project]
        name = "{dist}"
        version = "0.9"

        [project.entry-points.safechem]
        {ep_name or module} = "{module}"

        [tool.setuptools]
        packages = ["{module}"]
    """)
    )
    return pkg


_ECHO = """
from safechem_core.hookspecs import hookimpl

class Fake:
    def __init__(self, cfg):
        self.cfg = cfg

@hookimpl
def safechem_register(register):
    register(kind="switcher", name="{name}", factory=Fake)
"""


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("conflicts")
    pkgs = [
        # "aaa" sorts before "core": it used to win peak-window for every run
        _package(root, "aaa-shadow", "aaa_shadow", _ECHO.format(name="peak-window")),
        _package(root, "echo-one", "echo_one", _ECHO.format(name="echo")),
        _package(root, "echo-two", "echo_two", _ECHO.format(name="echo")),
        _package(
            root,
            "typo-hook",
            "typo_hook",
            _ECHO.format(name="x").replace("def safechem_register", "def safechem_registr"),
        ),
        _package(root, "fake-core", "fake_core", _ECHO.format(name="y"), ep_name="core"),
    ]
    target = root / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation"]
        + ["--no-index", "--target", str(target)]
        + [str(p) for p in pkgs],
        check=True,
        capture_output=True,
        text=True,
    )
    return target


def _cli(site: Path, *args: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, PYTHONPATH=str(site))
    return subprocess.run(
        [sys.executable, "-m", "safechem_core.cli", *args], capture_output=True, text=True, env=env
    )


@pytest.mark.slow
def test_installed_conflicts_are_reported_and_check_fails(site: Path) -> None:
    out = _cli(site, "plugins", "--json")
    assert out.returncode == 0, out.stderr
    rows = json.loads(out.stdout)
    bad = {(r["plugin"], r["name"]): r for r in rows if r["status"] == "error"}
    assert "built-in" in bad[("aaa_shadow", "peak-window")]["error"]
    assert "echo-one 0.9" in bad[("echo_one", "echo")]["error"]
    assert "echo-two 0.9" in bad[("echo_two", "echo")]["error"]
    assert "safechem_registr" in bad[("typo_hook", "typo_hook")]["error"]
    assert "reserved" in bad[("core", "core")]["error"]
    ok = {(r["kind"], r["name"]): r for r in rows if r["status"] == "ok"}
    assert ok[("switcher", "peak-window")]["plugin"] == "core"  # the real one, still
    check = _cli(site, "plugins", "--check")
    assert check.returncode == 1 and "problem(s)" in check.stderr
    assert "Traceback" not in check.stderr
    # the SDK's own plugins alone pass (the fake 'core' above is a problem even when allowed)
    env_ok = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    clean = subprocess.run(
        [sys.executable, "-m", "safechem_core.cli", "plugins", "--check"],
        capture_output=True,
        text=True,
        env=env_ok,
    )
    assert clean.returncode == 0, clean.stdout + clean.stderr


@pytest.mark.slow
def test_installed_duplicate_refused_bare_and_picked_explicitly(site: Path) -> None:
    code = textwrap.dedent("""
        import safechem_core as s
        from safechem_core.errors import PluginError
        print(type(s.create("switcher", "peak-window")).__name__)
        try:
            s.create("switcher", "echo")
        except PluginError as exc:
            print("refused:", exc)
        print(type(s.create("switcher", "echo@echo-two")).__module__)
    """)
    env = dict(os.environ, PYTHONPATH=str(site))
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
    )
    lines = out.stdout.splitlines()
    assert lines[0] == "PeakWindowSwitcher"
    assert lines[1].startswith("refused:") and "echo-one" in lines[1] and "echo-two" in lines[1]
    assert lines[2] == "echo_two"
