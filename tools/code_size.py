"""The largest modules and the longest functions of the package, from the sources (`ast`).

    python tools/code_size.py            # the top 5 of each, and how many exceed the limits
    python tools/code_size.py --top 20

A module's size is its line count; a function's length is its `def` through its last line
(decorators excluded, nested functions counted inside their parent and on their own). The
limits are CONVENTIONS': split modules before ~600 lines and functions before ~80.
"""

from __future__ import annotations

import argparse
import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MODULE_LIMIT = 600
FUNCTION_LIMIT = 80


def sources(root: Path = ROOT) -> list[Path]:
    """Every Python file of the package and the in-tree plugins."""
    return sorted((root / "safechem_core").rglob("*.py")) + sorted((root / "plugins").rglob("*.py"))


def functions(path: Path) -> list[tuple[int, str]]:
    """`(length in lines, "path:line qualified.name")` for every function in `path`."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out: list[tuple[int, str]] = []

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                length = (child.end_lineno or child.lineno) - child.lineno + 1
                name = f"{prefix}{child.name}"
                out.append((length, f"{path.relative_to(ROOT)}:{child.lineno} {name}"))
                visit(child, name + ".")
            elif isinstance(child, ast.ClassDef):
                visit(child, f"{prefix}{child.name}.")

    visit(tree, "")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--top", type=int, default=5, help="rows per table")
    args = parser.parse_args()
    files = sources()
    modules = sorted(
        (
            (len(p.read_text(encoding="utf-8").splitlines()), str(p.relative_to(ROOT)))
            for p in files
        ),
        reverse=True,
    )
    funcs = sorted((f for p in files for f in functions(p)), reverse=True)
    print(f"{len(files)} modules, {len(funcs)} functions")
    print(f"modules over {MODULE_LIMIT} lines: {sum(n > MODULE_LIMIT for n, _ in modules)}")
    for n, name in modules[: args.top]:
        print(f"  {n:5d}  {name}")
    print(f"functions over {FUNCTION_LIMIT} lines: {sum(n > FUNCTION_LIMIT for n, _ in funcs)}")
    for n, name in funcs[: args.top]:
        print(f"  {n:5d}  {name}")


if __name__ == "__main__":
    main()
