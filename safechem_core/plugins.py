"""The plugin manager: entry-point discovery, guarded loading and the component registry."""

from __future__ import annotations

import importlib
import importlib.metadata as md
import os
import re
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import pluggy

from . import hookspecs
from .errors import DependencyNotInstalled, PluginError, UnknownComponentError
from .schemas import KINDS, EmptyConfig, Registration, StrictModel, validate_model

ENTRY_POINT_GROUP = "safechem"
ENV_ALLOW = "SAFECHEM_PLUGINS"
ENV_DENY = "SAFECHEM_DISABLE_PLUGINS"
BUILTIN_MODULE = "safechem_core.builtin"
_NAME_RE = re.compile(r"^[a-z0-9][a-z0-9_.-]*$")

#: heavy modules -> the extra that installs them (for hints)
_EXTRA_FOR_MODULE = {
    "torch": "torch",
    "mujoco": "mujoco",
    "pybullet": "pybullet",
    "casadi": "fsm",
    "gymnasium": "gym",
    "matplotlib": "plot",
    "ray": "ray",
}


def install_hint(exc: BaseException) -> str | None:
    """A pip command for an ImportError of a known optional dependency, else None."""
    if isinstance(exc, ImportError):
        missing = (getattr(exc, "name", None) or "").split(".")[0]
        if missing in _EXTRA_FOR_MODULE:
            return f"pip install 'safechem-shield[{_EXTRA_FOR_MODULE[missing]}]'"
    return None


def _csv_env(env: Mapping[str, str], key: str) -> set[str] | None:
    raw = env.get(key)
    if raw is None or not raw.strip():
        return None
    return {part.strip() for part in raw.split(",") if part.strip()}


@dataclass
class _Entry:
    registration: Registration
    factory: Any  # str "module:attr" or a callable
    config: type[StrictModel]
    resolved: Callable[..., Any] | None = None


@dataclass
class _PluginInfo:
    name: str
    distribution: str | None = None
    version: str | None = None
    collected: bool = False
    names: list[tuple[str, str]] = field(default_factory=list)


class PluginHost:
    """Holds a pluggy manager and the registry built from its plugins' registrations.

    Args:
        entrypoints: discover plugins in the ``safechem`` entry-point group.
        builtins: register the core's own components even when entry points are off (when on,
            the core is found through its own entry point like any plugin).
        env: where to read ``SAFECHEM_PLUGINS`` / ``SAFECHEM_DISABLE_PLUGINS`` (default
            ``os.environ``).
    """

    def __init__(
        self,
        *,
        entrypoints: bool = True,
        builtins: bool = True,
        env: Mapping[str, str] | None = None,
    ) -> None:
        self.pm = pluggy.PluginManager(hookspecs.PROJECT)
        self.pm.add_hookspecs(hookspecs)
        env = os.environ if env is None else env
        self.allow = _csv_env(env, ENV_ALLOW)
        self.deny = _csv_env(env, ENV_DENY) or set()
        self._lock = threading.RLock()
        self._entries: dict[tuple[str, str], _Entry] = {}
        self._errors: list[Registration] = []
        self._plugins: dict[str, _PluginInfo] = {}
        if entrypoints:
            self._load_entrypoints()
        if builtins and "core" not in self._plugins and self._selected("core"):
            self.register_plugin(importlib.import_module(BUILTIN_MODULE), name="core")

    # ------------------------------------------------------------------ loading

    def _selected(self, name: str) -> bool:
        if name in self.deny:
            return False
        return self.allow is None or name in self.allow

    def _load_entrypoints(self) -> None:
        for ep in sorted(md.entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
            if not self._selected(ep.name) or ep.name in self._plugins:
                continue
            dist = getattr(ep, "dist", None)
            dist_name = dist.metadata["Name"] if dist is not None else None
            version = dist.version if dist is not None else None
            try:
                obj = ep.load()
            except Exception as exc:  # a broken plugin must not stop the others
                self._errors.append(
                    Registration(
                        kind="plugin",
                        name=ep.name,
                        factory=ep.value,
                        plugin=ep.name,
                        distribution=dist_name,
                        version=version,
                        status="error",
                        error=f"{type(exc).__name__}: {exc}",
                        hint=install_hint(exc)
                        or "reinstall the plugin's distribution or disable it with "
                        f"{ENV_DENY}={ep.name}",
                    )
                )
                continue
            self.register_plugin(obj, name=ep.name, distribution=dist_name, version=version)

    def register_plugin(
        self,
        plugin: object,
        name: str | None = None,
        *,
        distribution: str | None = None,
        version: str | None = None,
    ) -> str:
        """Register a plugin object (module, class or instance with `@hookimpl` functions)."""
        with self._lock:
            plugin_name = self.pm.register(plugin, name=name)
            if plugin_name is None:
                raise PluginError(f"plugin {name!r} is blocked or already registered")
            self._plugins[plugin_name] = _PluginInfo(plugin_name, distribution, version)
            return plugin_name

    def unregister_plugin(self, name: str) -> None:
        """Remove a plugin and everything it registered."""
        with self._lock:
            info = self._plugins.pop(name, None)
            if info is None:
                raise PluginError(f"no plugin named {name!r} is registered")
            self.pm.unregister(name=name)
            for key in info.names:
                self._entries.pop(key, None)
            self._errors = [r for r in self._errors if r.plugin != name]

    def _collect(self) -> None:
        """Call `safechem_register` on every plugin not yet asked (each in its own guard)."""
        with self._lock:
            for impl in self.pm.hook.safechem_register.get_hookimpls():
                info = self._plugins.get(impl.plugin_name)
                if info is None or info.collected:
                    continue
                info.collected = True
                try:
                    impl.function(register=self._make_register(info))
                except Exception as exc:
                    self._errors.append(
                        Registration(
                            kind="plugin",
                            name=info.name,
                            factory="safechem_register",
                            plugin=info.name,
                            distribution=info.distribution,
                            version=info.version,
                            status="error",
                            error=f"safechem_register raised {type(exc).__name__}: {exc}",
                            hint="fix the plugin's hook; its other components were not added",
                        )
                    )

    def _make_register(self, info: _PluginInfo) -> hookspecs.RegisterFn:
        def register(
            *,
            kind: str,
            name: str,
            factory: Any,
            config: Any = None,
            description: str = "",
            hint: str | None = None,
        ) -> None:
            problem = None
            if kind not in KINDS:
                problem = f"unknown kind {kind!r}; use one of {list(KINDS)}"
            elif not isinstance(name, str) or not _NAME_RE.match(name):
                problem = f"invalid name {name!r}; use lower case [a-z0-9_.-]"
            elif not (callable(factory) or (isinstance(factory, str) and ":" in factory)):
                problem = f"factory {factory!r} must be a 'module:attr' string or a callable"
            elif config is not None and not (
                isinstance(config, type) and issubclass(config, StrictModel)
            ):
                problem = f"config {config!r} must be a StrictModel subclass"
            elif (kind, name) in self._entries:
                other = self._entries[(kind, name)].registration.plugin
                problem = f"{kind} {name!r} is already registered by plugin {other!r}"
            factory_str = factory if isinstance(factory, str) else _qualified_name(factory)
            reg = Registration(
                kind=kind if isinstance(kind, str) else repr(kind),
                name=name if isinstance(name, str) else repr(name),
                factory=factory_str,
                plugin=info.name,
                distribution=info.distribution,
                version=info.version,
                description=description,
                hint=hint,
                status="error" if problem else "ok",
                error=problem,
            )
            if problem:
                self._errors.append(reg)
                return
            self._entries[(kind, name)] = _Entry(reg, factory, config or EmptyConfig)
            info.names.append((kind, name))

        return register

    # ------------------------------------------------------------------ queries

    def registrations(self, kind: str | None = None) -> list[Registration]:
        """Every registration (ok and failed), sorted by kind and name."""
        self._collect()
        rows = [e.registration for e in self._entries.values()] + list(self._errors)
        if kind is not None:
            rows = [r for r in rows if r.kind == kind]
        return sorted(rows, key=lambda r: (r.kind, r.name, r.plugin))

    def available(self, kind: str | None = None) -> dict[str, list[str]] | list[str]:
        """Names of working registrations: a list for one kind, else a dict kind -> names."""
        self._collect()
        if kind is not None:
            _check_kind(kind)
            return sorted(n for (k, n) in self._entries if k == kind)
        out: dict[str, list[str]] = {k: [] for k in KINDS}
        for k, n in self._entries:
            out[k].append(n)
        return {k: sorted(v) for k, v in out.items()}

    def config_model(self, kind: str, name: str) -> type[StrictModel]:
        """The pydantic model that validates a component's config."""
        return self._entry(kind, name).config

    def _entry(self, kind: str, name: str) -> _Entry:
        self._collect()
        _check_kind(kind)
        entry = self._entries.get((kind, name))
        if entry is None:
            known = self.available(kind)
            failed = [r for r in self._errors if r.name == name]
            extra = ""
            if failed:
                r = failed[0]
                extra = f" A plugin named {name!r} failed to load: {r.error}. Fix: {r.hint}."
            raise UnknownComponentError(
                f"no {kind} named {name!r} is registered; known {kind}s: {known}.{extra} "
                "See `safechem-shield plugins`."
            )
        return entry

    def resolve(self, kind: str, name: str) -> Callable[..., Any]:
        """Import (once) and return a component's factory."""
        entry = self._entry(kind, name)
        if entry.resolved is None:
            if callable(entry.factory):
                entry.resolved = entry.factory
            else:
                module_name, _, attr = entry.factory.partition(":")
                try:
                    module = importlib.import_module(module_name)
                except ImportError as exc:
                    hint = entry.registration.hint or install_hint(exc)
                    raise DependencyNotInstalled(
                        f"{kind} {name!r} (plugin {entry.registration.plugin!r}) cannot be "
                        f"imported: {exc}." + (f" Fix: {hint}" if hint else "")
                    ) from exc
                obj: Any = module
                try:
                    for part in attr.split("."):
                        obj = getattr(obj, part)
                except AttributeError as exc:
                    raise PluginError(
                        f"{kind} {name!r}: factory {entry.factory!r} names no attribute "
                        f"{attr!r} in {module_name} ({exc}); the plugin is broken"
                    ) from None
                entry.resolved = obj
        assert entry.resolved is not None
        return entry.resolved

    def create(self, kind: str, name: str, **config: Any) -> Any:
        """Build a component, validating `config` with its registered model."""
        entry = self._entry(kind, name)
        cfg = validate_model(entry.config, config, source=f"{kind} {name!r} config")
        return self.resolve(kind, name)(cfg)

    def plugin_rows(self) -> list[dict[str, Any]]:
        """Rows for `safechem-shield plugins --json`."""
        return [r.model_dump(mode="json") for r in self.registrations()]


def _qualified_name(obj: Any) -> str:
    return f"{getattr(obj, '__module__', '?')}:{getattr(obj, '__qualname__', '?')}"


def _check_kind(kind: str) -> None:
    if kind not in KINDS:
        raise UnknownComponentError(f"unknown kind {kind!r}; kinds are {list(KINDS)}")


_HOST: PluginHost | None = None
_HOST_LOCK = threading.Lock()


def get_host() -> PluginHost:
    """The process-wide plugin host (entry points on), built on first use."""
    global _HOST
    with _HOST_LOCK:
        if _HOST is None:
            _HOST = PluginHost()
        return _HOST


def set_host(host: PluginHost | None) -> PluginHost | None:
    """Swap the process-wide host (tests, embedding applications); returns the previous one."""
    global _HOST
    with _HOST_LOCK:
        previous, _HOST = _HOST, host
        return previous


def create(kind: str, name: str, **config: Any) -> Any:
    """Build a registered component: ``create("switcher", "peak-window", window=9)``.

    `config` is validated with the component's pydantic model; an unknown name is an error
    that lists the known ones.
    """
    return get_host().create(kind, name, **config)


def available(kind: str | None = None) -> dict[str, list[str]] | list[str]:
    """Registered names: ``available("simulator")`` -> list, ``available()`` -> dict by kind."""
    return get_host().available(kind)
