"""Entry-point discovery of pip-installed external plugins, including a broken one."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # pip-installs two plugins, then runs subprocesses


def _package(root: Path, dist: str, module: str, body: str) -> Path:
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
        version = "1.2.3"

        [project.entry-points.safechem]
        {module} = "{module}"

        [tool.setuptools]
        packages = ["{module}"]
    """)
    )
    return pkg


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("plugins")
    good = root / "safechem-hold"  # the README's example plugin, built from a copy
    shutil.copytree(EXAMPLE, good, ignore=shutil.ignore_patterns("tests", "*.egg-info", "build"))
    broken = _package(
        root,
        "safechem-broken",
        "safechem_broken",
        """
        import a_module_that_does_not_exist_anywhere  # noqa: F401
    """,
    )
    target = root / "site"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "-q",
            "--no-deps",
            "--no-build-isolation",
            "--no-index",
            "--target",
            str(target),
            str(good),
            str(broken),
        ],
        check=True,
        capture_output=True,
        text=True,
    )
    return target


EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "safechem-hold"


def _plugins_json(site: Path, **env: str) -> list[dict[str, object]]:
    environ = dict(os.environ, PYTHONPATH=str(site), **env)
    out = subprocess.run(
        [sys.executable, "-m", "safechem_core.cli", "plugins", "--json"],
        capture_output=True,
        text=True,
        env=environ,
        check=True,
    )
    return json.loads(out.stdout)


def test_external_plugin_discovered_and_broken_one_reported(site: Path) -> None:
    rows = _plugins_json(site)
    by_name = {(r["kind"], r["name"]): r for r in rows}
    hold = by_name[("backup", "hold")]
    assert hold["status"] == "ok"
    assert hold["distribution"] == "safechem-hold" and hold["version"] == "0.1.0"
    assert hold["plugin"] == "hold"
    broken = by_name[("plugin", "safechem_broken")]
    assert broken["status"] == "error"
    assert "a_module_that_does_not_exist_anywhere" in str(broken["error"])
    assert broken["hint"]
    # every other plugin still loaded
    assert by_name[("calibrator", "kde")]["status"] == "ok"
    assert by_name[("switcher", "peak-window")]["status"] == "ok"
    for row in rows:
        assert {"kind", "name", "plugin", "distribution", "version", "status", "error"} <= set(row)


def test_denylist_skips_plugins(site: Path) -> None:
    rows = _plugins_json(site, SAFECHEM_DISABLE_PLUGINS="safechem_broken,hold")
    names = {r["name"] for r in rows}
    assert "hold" not in names and "safechem_broken" not in names
    assert "kde" in names


def test_allowlist_loads_only_named(site: Path) -> None:
    rows = _plugins_json(site, SAFECHEM_PLUGINS="hold")
    assert {(r["kind"], r["name"]) for r in rows} == {("backup", "hold")}


def test_installed_example_passes_its_conformance_test(site: Path) -> None:
    environ = dict(os.environ, PYTHONPATH=str(site))
    out = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(EXAMPLE / "tests")],
        capture_output=True,
        text=True,
        env=environ,
    )
    assert out.returncode == 0, out.stdout + out.stderr
    assert "1 passed" in out.stdout


def test_installed_example_is_created_with_validated_config(site: Path) -> None:
    code = (
        "import safechem_core as s; b = s.create('backup', 'hold', open_gripper=True);"
        "print(type(b).__name__, b.cfg.open_gripper)"
    )
    environ = dict(os.environ, PYTHONPATH=str(site))
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=environ, check=True
    )
    assert out.stdout.split() == ["HoldBackup", "True"]
