"""Load task specs from the data files shipped in this package (``<name>.toml``).

A task file names its object and fixtures by catalogue key (``catalog.toml``); loading
resolves them into a self-contained, validated `TaskSpec`.
"""

from __future__ import annotations

import functools
import sys
from importlib import resources
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from ..schemas import validate_model
from .spec import TaskSpec

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

#: the built-in tasks, in the paper's order
TASK_NAMES: tuple[str, ...] = ("lift", "pick_place", "insertion")

_PACKAGE = "safechem_core.tasks"


def _read_toml(text: str, source: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not valid TOML ({exc}). Fix: correct the file.") from None


@functools.lru_cache(maxsize=1)
def catalog() -> dict[str, dict[str, Any]]:
    """The glassware and fixture catalogue: ``{"objects": {...}, "fixtures": {...}}``."""
    text = resources.files(_PACKAGE).joinpath("catalog.toml").read_text(encoding="utf-8")
    data = _read_toml(text, "safechem_core/tasks/catalog.toml")
    return {"objects": data.get("objects", {}), "fixtures": data.get("fixtures", {})}


def _resolve(data: dict[str, Any], key: str, section: str, source: str) -> None:
    ref = data.get(key)
    if not isinstance(ref, str):
        return  # absent, or given inline as a table
    entries = catalog()[section]
    if ref not in entries:
        raise ConfigError(
            f"{source}: {key} = {ref!r} is not in the catalogue; known {section}: "
            f"{sorted(entries)}. Fix: use one of those or give the {key} inline as a table."
        )
    data[key] = {"name": ref, **entries[ref]}


def task_from_dict(data: dict[str, Any], *, source: str = "task") -> TaskSpec:
    """Validate a task given as a dict (catalogue keys allowed for object and fixtures)."""
    data = dict(data)
    _resolve(data, "object", "objects", source)
    _resolve(data, "start_fixture", "fixtures", source)
    _resolve(data, "goal_fixture", "fixtures", source)
    spec: TaskSpec = validate_model(TaskSpec, data, source=source)
    return spec


def load_task_file(path: str | Path) -> TaskSpec:
    """Load a task spec from a TOML file of the same layout as the built-in ones."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read the task file ({exc}). Fix: check the path.") from None
    return task_from_dict(_read_toml(text, str(p)), source=str(p))


def load_task(name: str) -> TaskSpec:
    """The built-in task `name` (one of `TASK_NAMES`); a fresh copy the caller may modify."""
    return _load_builtin(name).model_copy(deep=True)


@functools.lru_cache(maxsize=16)
def _load_builtin(name: str) -> TaskSpec:
    if name not in TASK_NAMES:
        raise ConfigError(
            f"task {name!r} is unknown; built-in tasks are {list(TASK_NAMES)}. Fix: use one of "
            "those (or load_task_file(path) for a custom task)."
        )
    source = f"safechem_core/tasks/{name}.toml"
    text = resources.files(_PACKAGE).joinpath(f"{name}.toml").read_text(encoding="utf-8")
    return task_from_dict(_read_toml(text, source), source=source)
