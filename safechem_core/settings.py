"""A component's settings from its config model, or from the model's fields by name.

The one helper for the keyword form of a constructor (CONVENTIONS: the config model is the
single source of a component's settings); plugins use it as the core does.
"""

from __future__ import annotations

from typing import Any, TypeVar

from .errors import ConfigError
from .schemas import StrictModel, validate_model

M = TypeVar("M", bound=StrictModel)


def settings_model(model: type[M], config: Any, fields: dict[str, Any], owner: str) -> M:
    """`config` if it is a `model` instance, else `fields` validated into one.

    Why: the config model is the one source of a component's settings (defaults, bounds);
    the keyword form validates into it rather than repeating its defaults.

    Raises:
        ConfigError: `config` is not a `model` (e.g. positional settings), both are given,
            or a field is invalid (the message names it).
    """
    if config is not None and fields:
        raise ConfigError(
            f"{owner}: got a config and the fields {sorted(fields)}. Fix: pass one, e.g. "
            f"{owner}({model.__name__}(...)) or {owner}(**fields)."
        )
    if config is None:
        return validate_model(model, fields, source=owner)
    if not isinstance(config, model):
        names = list(model.model_fields)
        raise ConfigError(
            f"{owner}: config is {config!r} ({type(config).__name__}), not a {model.__name__}. "
            f"Fix: pass {owner}({model.__name__}(...)), or the settings by name, e.g. "
            f"{owner}({names[0]}=...); the fields are {names}."
        )
    return config
