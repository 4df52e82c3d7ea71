"""The base of every SDK model, and reading one from a file or a dict with readable errors.

`StrictModel` forbids unknown keys (a typo is an error, not a silent default) and validates on
assignment. `load_model` / `validate_model` turn pydantic's `ValidationError` into a
`ConfigError` that names the file, each bad field and its value. Re-exported by
`safechem_core.schemas`, where most code imports them from.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any, ClassVar

from pydantic import BaseModel, ConfigDict, ValidationError, model_validator

from .errors import ConfigError


class StrictModel(BaseModel):
    """Base of every SDK model: unknown keys are an error."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)


def renamed_key(data: Any, old: str, new: str, model: str) -> Any:
    """`data` (a model's input) with the key `old`, a field's name before it was renamed, moved
    to `new`, for a `model_validator(mode="before")`; both keys with different values are an
    error (the value would be ambiguous)."""
    if not isinstance(data, dict) or old not in data:
        return data
    out = dict(data)
    value = out.pop(old)
    if new in out and out[new] is not None and value is not None and out[new] != value:
        raise ValueError(
            f"{model}: {new} {out[new]!r} and {old} {value!r} (its old name) disagree. Fix: "
            f"keep {new} only."
        )
    if out.get(new) is None:
        out[new] = value
    return out


def old_key_in_schema(old: str, new: str) -> Any:
    """A ``json_schema_extra`` that lists `old` (the field `new`'s name before it was renamed)
    as a deprecated property, so files written before the rename validate against the
    published schema as they do against the model."""

    def extra(schema: dict[str, Any]) -> None:
        current = schema.get("properties", {}).get(new, {})
        schema.setdefault("properties", {})[old] = {
            **{k: v for k, v in current.items() if k not in ("title", "description")},
            "deprecated": True,
            "description": f"the old name of {new} (files written before the rename)",
        }
        required = schema.get("required", [])
        if new in required:  # either name satisfies it
            required.remove(new)
            schema["anyOf"] = [{"required": [new]}, {"required": [old]}]

    return extra


def old_spelling(data: dict[str, Any], old: str, new: str) -> dict[str, Any]:
    """`data` with the key `new` under its name before the rename, `old` (for a hash that
    runs recorded before the rename: it must not move with the name)."""
    return {(old if key == new else key): value for key, value in data.items()}


def _renamed_in_schema(schema: dict[str, Any], cls: type[Any]) -> None:
    old, new = cls.RENAMED
    if old:
        old_key_in_schema(old, new)(schema)


class RenamedField(StrictModel):
    """Base of a model one of whose fields was renamed, ``RENAMED = (old, new)``: input under
    the old key loads (`renamed_key`, silently: files are data, and pydantic validates files
    and keywords alike), the JSON Schema lists the old key as deprecated
    (`old_key_in_schema`), and a subclass's read property of the old name returns
    `_old_name()`, which warns with a `DeprecationWarning`."""

    RENAMED: ClassVar[tuple[str, str]] = ("", "")
    model_config = ConfigDict(**StrictModel.model_config, json_schema_extra=_renamed_in_schema)

    @model_validator(mode="before")
    @classmethod
    def _renamed_field(cls, data: Any) -> Any:
        old, new = cls.RENAMED
        return renamed_key(data, old, new, cls.__name__) if old else data

    def _renamed_note(self) -> str:
        old, new = self.RENAMED
        return (
            f"{type(self).__name__}.{old} is deprecated: it is now called {new} (same value). "
            f"Fix: read {new}."
        )

    def _old_name(self) -> Any:
        warnings.warn(self._renamed_note(), DeprecationWarning, stacklevel=3)
        return getattr(self, self.RENAMED[1])


def load_model(model: type[StrictModel], path: str | Path) -> Any:
    """Read a JSON file into `model`, with errors that name the file and the field."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{p}: file not found. Fix: check the path.") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"{p}: not a UTF-8 text file (byte {exc.start}); it is corrupted or not JSON. "
            "Fix: regenerate it."
        ) from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read ({exc})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(
            f"{p}: not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg}); the file "
            "may be truncated or hand-edited. Fix: regenerate it."
        ) from None
    return validate_model(model, data, source=str(p))


def validate_model(model: type[StrictModel], data: Any, *, source: str = "config") -> Any:
    """`model.model_validate(data)` with a `ConfigError` naming each bad field and its value."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc, source=source, model=model)) from None


def format_validation_error(
    exc: ValidationError, *, source: str, model: type[BaseModel] | None = None
) -> str:
    """One readable paragraph per pydantic error: where, what value, what is expected."""
    name = model.__name__ if model is not None else exc.title
    lines = [f"{source}: invalid {name} ({exc.error_count()} problem(s)):"]
    for err in exc.errors():
        loc = ".".join(str(part) for part in err["loc"]) or "(top level)"
        value = err.get("input")
        shown = repr(value)
        if len(shown) > 80:
            shown = shown[:77] + "..."
        hint = ""
        if err["type"] == "missing":
            lines.append(f"  - field {loc!r} is missing. Fix: add this field.")
            continue
        if err["type"] == "extra_forbidden":
            known = sorted(model.model_fields) if model is not None else []
            hint = f" Fix: remove it or use one of {known}."
        lines.append(f"  - field {loc!r} = {shown}: {err['msg']}.{hint}")
    return "\n".join(lines)
