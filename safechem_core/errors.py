"""The SDK's error hierarchy: one base, one subclass per area.

Every message names the field or file, the offending value and the fix, because the people who
read them are running a pipeline, not debugging ours.
"""

from __future__ import annotations

from typing import Any


class SafechemError(Exception):
    """Base of every error the SDK raises on purpose."""


class ConfigError(SafechemError, ValueError):
    """A configuration value is missing, mistyped or out of range."""


class PluginError(SafechemError):
    """A plugin could not be found, loaded or registered."""


class UnknownComponentError(PluginError, KeyError):
    """`create(kind, name)` was asked for a name nobody registered."""

    def __str__(self) -> str:  # KeyError would repr() the message
        return str(self.args[0]) if self.args else ""


class DependencyNotInstalled(PluginError, ImportError):
    """An optional dependency of a plugin is missing; the message carries the pip command."""


class CalibrationError(SafechemError, ValueError):
    """Samples cannot be calibrated (too few, negative, non-finite)."""


class CheckpointError(SafechemError):
    """A checkpoint is corrupted, foreign, or does not match the thresholds bound to it."""


class DatasetError(SafechemError):
    """A dataset file is missing keys, has wrong shapes, or cannot be read."""


class SimulationError(SafechemError):
    """A simulator failed or was asked for something it cannot do."""


class RenderUnavailable(SimulationError):
    """No OpenGL backend (EGL or OSMesa) is available for offscreen rendering."""


class BridgeError(SafechemError):
    """The UDP robot bridge cannot resolve, bind or send (spec/BRIDGE.md)."""


class PacketError(BridgeError, ValueError):
    """A bridge packet cannot be encoded (bad values) or decoded (corrupted, foreign)."""


class ConformanceError(SafechemError, AssertionError):
    """A component broke its interface contract (raised by `safechem_core.testing`)."""


def dependency_hint(package: str, extra: str) -> str:
    """The one-line fix for a missing optional dependency."""
    return f"pip install 'safechem-shield[{extra}]'  (provides {package})"


def require(module: str, extra: str, *, package: str | None = None) -> Any:
    """Import an optional dependency or raise `DependencyNotInstalled` with the pip command."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise DependencyNotInstalled(
            f"this feature needs the optional dependency {package or module!r}, which is not "
            f"installed ({exc}). Fix: {dependency_hint(package or module, extra)}"
        ) from exc
