"""The package's layers point one way: an import graph read with `ast` from the sources.

Bottom to top: the core (``safechem_core`` outside ``pipeline`` / ``cli`` / ``testing``), the
in-tree plugins (``plugins/*``), the pipeline (``safechem_core.pipeline``), the CLI
(``safechem_core.cli``, ``python -m safechem_core``). A module may use its own layer and the
layers below it, never one above. The conformance kit (``safechem_core.testing``) stands beside
the stack: it may use everything but the CLI, and no production module may use it.

An edge is any ``import`` / ``from ... import`` anywhere in a module (lazy imports inside
functions and ``TYPE_CHECKING`` blocks count: they are dependencies all the same) and any string
constant that names one of our modules as ``"module"`` or ``"module:attr"`` (the registry's lazy
factories, ``importlib.import_module("...")``): a string reference is a dependency that is
merely resolved later. The rule is docs/architecture.md's "Layers".
"""

from __future__ import annotations

import ast
import re
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PLUGIN_PACKAGES = tuple(sorted(p.parent.name for p in (ROOT / "plugins").glob("*/__init__.py")))
OURS = ("safechem_core", *PLUGIN_PACKAGES)

#: rank in the stack; an edge to a higher rank is a back edge
RANK = {"core": 0, "plugins": 1, "pipeline": 2, "cli": 3}
#: modules that aggregate every layer by design and are imported by nothing below them:
#: the schema exporter lists the models of the core, the pipeline and the plugins
TOP_LEVEL_TOOLS = ("safechem_core.schema_export",)

_MODULE_STRING = re.compile(r"^(?:" + "|".join(map(re.escape, OURS)) + r")(?:\.\w+)*(?::[\w.]+)?$")


def layer_of(module: str) -> str | None:
    """The layer of a dotted module name, or None for a module that is not ours."""
    if module == "safechem_core.__main__" or _within(module, "safechem_core.cli"):
        return "cli"
    if module in TOP_LEVEL_TOOLS:
        return "cli"
    if _within(module, "safechem_core.pipeline"):
        return "pipeline"
    if _within(module, "safechem_core.testing"):
        return "testing"
    if _within(module, "safechem_core"):
        return "core"
    if module.split(".")[0] in PLUGIN_PACKAGES:
        return "plugins"
    return None


def _within(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


def allowed(source: str, target: str) -> bool:
    """May a module of layer `source` depend on one of layer `target`?"""
    if source == target:
        return True
    if target == "testing":
        return False  # production never depends on the kit; the kit is not a layer below
    if source == "testing":
        return target != "cli"
    return RANK[target] < RANK[source]


@dataclass(frozen=True)
class Edge:
    path: str
    line: int
    source: str
    target: str

    def __str__(self) -> str:
        return (
            f"{self.path}:{self.line}: {self.source} ({layer_of(self.source)}) -> "
            f"{self.target} ({layer_of(self.target)})"
        )


def module_name(path: Path, root: Path) -> str:
    """``safechem_core/pipeline/toy.py`` -> ``safechem_core.pipeline.toy``; plugins/ dropped."""
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[0] == "plugins":
        parts = parts[1:]
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def edges_of(source: str, text: str, is_package: bool, path: str = "<string>") -> list[Edge]:
    """Every reference from module `source` (its code `text`) to one of our modules."""
    package = source if is_package else source.rpartition(".")[0]
    out: list[Edge] = []
    for node in ast.walk(ast.parse(text)):
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            # `from pkg import sub` may name a submodule: count both
            targets = [module] + [f"{module}.{a.name}" for a in node.names if a.name != "*"]
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            if _MODULE_STRING.match(node.value):
                targets = [node.value.partition(":")[0]]
        for target in targets:
            if layer_of(target) is not None:
                out.append(Edge(path, getattr(node, "lineno", 0), source, target))
    return out


def back_edges(modules: dict[str, tuple[str, bool, str]]) -> list[Edge]:
    """`modules`: name -> (source text, is a package, path); the edges that break the rule."""
    bad = []
    for name, (text, is_package, path) in sorted(modules.items()):
        src = layer_of(name)
        assert src is not None, name
        seen = set()  # `from a import b, c` is one edge per layer, not one per name
        for edge in edges_of(name, text, is_package, path):
            dst = layer_of(edge.target)
            if dst is not None and not allowed(src, dst) and (edge.line, dst) not in seen:
                seen.add((edge.line, dst))
                bad.append(edge)
    return bad


def package_sources(root: Path = ROOT) -> dict[str, tuple[str, bool, str]]:
    files = sorted((root / "safechem_core").rglob("*.py"))
    for package in PLUGIN_PACKAGES:
        files += sorted((root / "plugins" / package).rglob("*.py"))
    return {
        module_name(p, root): (
            p.read_text(encoding="utf-8"),
            p.name == "__init__.py",
            str(p.relative_to(root)),
        )
        for p in files
    }


def test_the_package_has_no_back_edge() -> None:
    sources = package_sources()
    assert "safechem_core.shield" in sources and "safechem_core.cli" in sources
    assert {layer_of(m) for m in sources} == {"core", "plugins", "pipeline", "cli", "testing"}
    bad = back_edges(sources)
    assert not bad, (
        "imports against the layers (core < plugins < pipeline < cli; nothing in production "
        "uses safechem_core.testing; see docs/architecture.md). Fix: move the code to the layer "
        "that needs it, or pass it in from above:\n  " + "\n  ".join(map(str, bad))
    )


def test_only_the_cli_parses_arguments_and_exits() -> None:
    """argparse, exit statuses and `sys.exit` belong to the CLI (CONVENTIONS: the CLI owns them)."""
    bad = []
    for name, (text, _, path) in package_sources().items():
        if layer_of(name) == "cli":
            continue
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.Import) and any(a.name == "argparse" for a in node.names):
                bad.append(f"{path}:{node.lineno}: import argparse")
            elif isinstance(node, ast.ImportFrom) and node.module == "argparse":
                bad.append(f"{path}:{node.lineno}: from argparse import ...")
            elif isinstance(node, ast.Attribute) and node.attr == "exit":
                if isinstance(node.value, ast.Name) and node.value.id == "sys":
                    bad.append(f"{path}:{node.lineno}: sys.exit")
    assert not bad, "only safechem_core.cli parses arguments and exits:\n  " + "\n  ".join(bad)


# ---------------------------------------------------------------- the checker itself


def _one(name: str, text: str, is_package: bool = False) -> list[str]:
    return [e.target for e in back_edges({name: (text, is_package, name)})]


@pytest.mark.parametrize(
    ("name", "text", "target"),
    [
        ("safechem_core.pipeline.run_dir", "from ..cli.version_cmd import versions", "cli"),
        ("safechem_core.builtin", "from .testing.doubles import ToyBackup", "testing"),
        ("safechem_core.builtin", "from .pipeline.toy import RiskyToyConfig", "pipeline"),
        ("safechem_core.envelope", "def f():\n    import safechem_fsm.ik\n", "plugins"),
        ("safechem_mujoco.env", "from safechem_core.cli import main", "cli"),
        ("safechem_core.plugins", "F = 'safechem_core.testing.doubles:ToyTaskEnv'", "testing"),
        ("safechem_core.pipeline", "from . import stages\nfrom ..cli import flags", "cli"),
        ("safechem_core.testing.simulator", "from ..cli import main", "cli"),
    ],
)
def test_a_back_edge_is_found(name: str, text: str, target: str) -> None:
    found = _one(name, text, is_package=name == "safechem_core.pipeline")
    assert found and all(layer_of(t) == target for t in found), found


@pytest.mark.parametrize(
    ("name", "text"),
    [
        ("safechem_core.cli.demo_cmd", "from ..pipeline.demo import run_demo"),
        ("safechem_core.pipeline.demo", "from ..shield import Shield"),
        ("safechem_mujoco.env", "from safechem_core.tasks import BatchedTaskEnv"),
        ("safechem_core.testing.backup", "from ..toy import ToyTaskEnv"),
        ("safechem_core.builtin", "F = 'safechem_core.calibration:KdeCalibrator'"),
        ("safechem_core.builtin", "D = 'reference double (safechem_core.testing)'"),
        ("safechem_core.shield", "import numpy as np\nfrom typing import TYPE_CHECKING"),
    ],
)
def test_a_forward_edge_is_allowed(name: str, text: str) -> None:
    assert _one(name, text) == []
