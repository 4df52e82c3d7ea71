"""Small helpers the conformance checks share: every failure says what to fix."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import ConformanceError


def fail(component: Any, problem: str, fix: str) -> None:
    """Raise a `ConformanceError` naming the component, the problem and the fix."""
    name = type(component).__name__
    raise ConformanceError(f"{name}: {problem}. Fix: {fix}")


def expect_array(
    component: Any,
    value: Any,
    what: str,
    shape: tuple[int, ...],
    *,
    dtype_kind: str | None = None,
    finite: bool = False,
    fix: str | None = None,
) -> np.ndarray:
    """Check that `value` is an ndarray of `shape` (and dtype kind / finiteness)."""
    if not isinstance(value, np.ndarray):
        fail(
            component,
            f"{what} is a {type(value).__name__}, not a numpy array",
            fix or f"return np.ndarray of shape {shape}",
        )
    if value.shape != shape:
        fail(
            component,
            f"{what} has shape {value.shape}, expected {shape}",
            fix or f"return shape {shape}",
        )
    if dtype_kind is not None and value.dtype.kind not in dtype_kind:
        fail(
            component,
            f"{what} has dtype {value.dtype}, expected kind {dtype_kind!r}",
            fix or f"cast {what} (e.g. .astype(np.float64) or bool)",
        )
    if finite and not np.all(np.isfinite(value)):
        fail(component, f"{what} contains NaN or inf", fix or f"keep {what} finite")
    return value


def expect_declared(component: Any, name: str, types: tuple[type, ...], fix: str) -> Any:
    """Check that the declared attribute `name` has one of `types` (a bool is no int here).

    Every attribute a host reads is declared on the component's interface with a default, so
    plain attribute access is the check; a wrong type would be misread (``"no"`` is truthy).
    """
    value = getattr(component, name)
    is_bool = isinstance(value, bool | np.bool_)
    if not isinstance(value, types) or (is_bool and bool not in types):
        allowed = " or ".join("None" if t is type(None) else t.__name__ for t in types)
        fail(component, f"{name} is {value!r} ({type(value).__name__}), not {allowed}", fix)
    return value
