"""The plugin manager: entry-point discovery, guarded loading and the component registry.

Names are resolved in one place (`PluginHost._entry`), with three rules:

* a name the core registers (plugin ``core``) is the core's: another plugin registering it is
  listed as an error and ignored, whatever order the entry points load in;
* a name two other plugins register is ambiguous: ``create()`` refuses the bare name and names
  both distributions; the user picks one as ``name@distribution`` (or ``name@plugin``, the
  entry point's name), in Python or in a config's ``name`` field;
* hook implementations are checked against the specs when a plugin registers: a misspelled
  ``@hookimpl`` (pluggy would call it never) and a ``safechem_*`` function without the marker
  are listed as errors.

``safechem-shield plugins --check`` exits non-zero when any row is an error.
"""

from __future__ import annotations

import difflib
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
BUILTIN_PLUGIN = "core"
HOOK_PREFIX = "safechem_"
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
    builtin: bool = False
    names: list[tuple[str, str]] = field(default_factory=list)

    def matches(self, pick: str) -> bool:
        """Whether `pick` (from ``name@pick``) names this plugin or its distribution."""
        want = _norm(pick)
        return want == _norm(self.name) or (
            self.distribution is not None and want == _norm(self.distribution)
        )

    def label(self) -> str:
        dist = self.distribution or "no distribution"
        return f"plugin {self.name!r} ({dist}{' ' + self.version if self.version else ''})"


def _norm(name: str) -> str:
    # distribution names compare case-insensitively with - _ . equivalent (PEP 503)
    return re.sub(r"[-_.]+", "-", name).lower()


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
        #: every registration of each (kind, name), in registration order
        self._entries: dict[tuple[str, str], list[_Entry]] = {}
        self._errors: list[Registration] = []
        self._plugins: dict[str, _PluginInfo] = {}
        if entrypoints:
            self._load_entrypoints()
        if builtins and BUILTIN_PLUGIN not in self._plugins and self._selected(BUILTIN_PLUGIN):
            self.register_plugin(importlib.import_module(BUILTIN_MODULE), name=BUILTIN_PLUGIN)

    # ------------------------------------------------------------------ loading

    def _selected(self, name: str) -> bool:
        if name in self.deny:
            return False
        return self.allow is None or name in self.allow

    def _load_entrypoints(self) -> None:
        for ep in sorted(md.entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
            if not self._selected(ep.name):
                continue
            dist = getattr(ep, "dist", None)
            dist_name = dist.metadata["Name"] if dist is not None else None
            version = dist.version if dist is not None else None
            if ep.name in self._plugins and ep.name != BUILTIN_PLUGIN:
                continue  # the same entry point seen twice on the path
            if ep.name == BUILTIN_PLUGIN and ep.value != BUILTIN_MODULE:
                self._plugin_error(
                    ep.name,
                    ep.value,
                    dist_name,
                    version,
                    f"entry point name {BUILTIN_PLUGIN!r} is reserved for the SDK's builtins "
                    f"({BUILTIN_MODULE}); this one points at {ep.value!r} and was not loaded",
                    "rename the entry point in the plugin's pyproject.toml",
                )
                continue
            if ep.name in self._plugins:
                continue  # the SDK's own core entry point, seen twice
            try:
                obj = ep.load()
                self.register_plugin(obj, name=ep.name, distribution=dist_name, version=version)
            except Exception as exc:  # a broken plugin must not stop the others
                self._plugin_error(
                    ep.name,
                    ep.value,
                    dist_name,
                    version,
                    f"{type(exc).__name__}: {exc}",
                    install_hint(exc)
                    or "reinstall the plugin's distribution or disable it with "
                    f"{ENV_DENY}={ep.name}",
                )

    def _plugin_error(
        self,
        name: str,
        factory: str,
        distribution: str | None,
        version: str | None,
        error: str,
        hint: str,
    ) -> None:
        self._errors.append(
            Registration(
                kind="plugin",
                name=name,
                factory=factory,
                plugin=name,
                distribution=distribution,
                version=version,
                status="error",
                error=error,
                hint=hint,
            )
        )

    def register_plugin(
        self,
        plugin: object,
        name: str | None = None,
        *,
        distribution: str | None = None,
        version: str | None = None,
    ) -> str:
        """Register a plugin object (module, class or instance with `@hookimpl` functions).

        Raises:
            PluginError: the name is taken, or a hook's arguments do not match its spec.
        """
        with self._lock:
            try:
                plugin_name = self.pm.register(plugin, name=name)
            except pluggy.PluginValidationError as exc:
                raise PluginError(
                    f"plugin {name!r}: {exc}. Fix: the hook must take the arguments its spec "
                    "declares (safechem_core.hookspecs), e.g. safechem_register(register)."
                ) from None
            except ValueError as exc:  # pluggy: the name or the object is already registered
                raise PluginError(f"plugin {name!r} cannot be registered: {exc}") from None
            if plugin_name is None:
                raise PluginError(f"plugin {name!r} is blocked or already registered")
            info = _PluginInfo(
                plugin_name,
                distribution,
                version,
                builtin=plugin_name == BUILTIN_PLUGIN
                and getattr(plugin, "__name__", None) == BUILTIN_MODULE,
            )
            self._plugins[plugin_name] = info
            self._check_hooks(plugin, info)
            return plugin_name

    def _check_hooks(self, plugin: object, info: _PluginInfo) -> None:
        """Record hook implementations pluggy would never call (why: a misspelled hook makes a
        plugin silently register nothing)."""
        specs = sorted(n for n in dir(hookspecs) if n.startswith(HOOK_PREFIX))
        for caller in self.pm.get_hookcallers(plugin) or []:
            if caller.has_spec():
                continue
            for impl in caller.get_hookimpls():
                if impl.plugin is plugin and not impl.optionalhook:
                    self._hook_error(info, caller.name, "is not a hook of the SDK", specs)
        for attr in dir(plugin):
            if not attr.startswith(HOOK_PREFIX):
                continue
            value = getattr(plugin, attr, None)
            if callable(value) and self.pm.parse_hookimpl_opts(plugin, attr) is None:
                self._hook_error(info, attr, "is not marked @hookimpl; pluggy ignores it", specs)

    def _hook_error(self, info: _PluginInfo, attr: str, problem: str, specs: list[str]) -> None:
        close = difflib.get_close_matches(attr, specs, n=1)
        if attr in specs:
            hint = "decorate it with safechem_core.hookspecs.hookimpl"
        elif close:
            hint = f"rename it {close[0]!r} (the hook it looks like)"
        else:
            hint = f"the hooks are {specs}; mark helpers optionalhook=True or rename them"
        self._errors.append(
            Registration(
                kind="plugin",
                name=info.name,
                factory=attr,
                plugin=info.name,
                distribution=info.distribution,
                version=info.version,
                status="error",
                error=f"function {attr!r} {problem}",
                hint=hint,
            )
        )

    def unregister_plugin(self, name: str) -> None:
        """Remove a plugin and everything it registered."""
        with self._lock:
            info = self._plugins.pop(name, None)
            if info is None:
                raise PluginError(f"no plugin named {name!r} is registered")
            self.pm.unregister(name=name)
            for key in info.names:
                rest = [e for e in self._entries.get(key, []) if e.registration.plugin != name]
                if rest:
                    self._entries[key] = rest
                else:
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
            elif (kind, name) in info.names:
                problem = f"{kind} {name!r} is registered twice by plugin {info.name!r}"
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
            self._entries.setdefault((kind, name), []).append(
                _Entry(reg, factory, config or EmptyConfig)
            )
            info.names.append((kind, name))

        return register

    # ------------------------------------------------------------------ queries

    def _info(self, entry: _Entry) -> _PluginInfo:
        return self._plugins[entry.registration.plugin]

    def _conflict(self, key: tuple[str, str]) -> tuple[_Entry | None, list[tuple[_Entry, str]]]:
        """(the entry a bare name resolves to or None, [(entry, why it is refused)])."""
        kind, name = key
        cands = self._entries.get(key, [])
        core = [e for e in cands if self._info(e).builtin]
        if core:
            others = [e for e in cands if e is not core[0]]
            why = (
                f"{kind} {name!r} is a built-in of the SDK (plugin {BUILTIN_PLUGIN!r}); a plugin "
                "cannot shadow it, so this registration is ignored"
            )
            return core[0], [(e, why) for e in others]
        if len(cands) > 1:
            labels = " and ".join(self._info(e).label() for e in cands)
            why = (
                f"{kind} {name!r} is registered by {labels}; create() refuses the bare name "
                "rather than guess"
            )
            return None, [(e, why) for e in cands]
        return (cands[0] if cands else None), []

    def _qualified(self, entry: _Entry) -> str:
        """``name@distribution``, or ``name@plugin`` where the distribution does not tell
        the registrations of that name apart (two plugins of one distribution)."""
        info, reg = self._info(entry), entry.registration
        same = [
            e
            for e in self._entries.get((reg.kind, reg.name), [])
            if self._info(e).distribution == info.distribution
        ]
        pick = info.distribution if info.distribution and len(same) == 1 else info.name
        return f"{reg.name}@{pick}"

    def registrations(self, kind: str | None = None) -> list[Registration]:
        """Every registration (ok and failed), sorted by kind and name."""
        self._collect()
        rows = list(self._errors)
        for key, cands in self._entries.items():
            winner, refused = self._conflict(key)
            bad = {id(e): why for e, why in refused}
            for e in cands:
                reg = e.registration
                if id(e) in bad:
                    hint = (
                        "rename it in the plugin (built-in names are reserved)"
                        if winner is not None
                        else f"rename it in the plugin, or pick it as {self._qualified(e)!r}"
                    )
                    reg = reg.model_copy(
                        update={"status": "error", "error": bad[id(e)], "hint": hint}
                    )
                rows.append(reg)
        if kind is not None:
            rows = [r for r in rows if r.kind == kind]
        return sorted(rows, key=lambda r: (r.kind, r.name, r.plugin))

    def problems(self) -> list[Registration]:
        """The rows of `registrations` that are errors (what ``plugins --check`` reports)."""
        return [r for r in self.registrations() if r.status == "error"]

    def available(self, kind: str | None = None) -> dict[str, list[str]] | list[str]:
        """Names that `create` accepts: a list for one kind, else a dict kind -> names.

        A name two plugins register appears only qualified (``name@distribution``)."""
        self._collect()
        if kind is not None:
            _check_kind(kind)
        out: dict[str, list[str]] = {k: [] for k in KINDS}
        for key, cands in self._entries.items():
            winner, _ = self._conflict(key)
            if winner is not None:
                out[key[0]].append(key[1])
            else:
                out[key[0]].extend(self._qualified(e) for e in cands)
        if kind is not None:
            return sorted(out[kind])
        return {k: sorted(v) for k, v in out.items()}

    def config_model(self, kind: str, name: str) -> type[StrictModel]:
        """The pydantic model that validates a component's config."""
        return self._entry(kind, name).config

    def _entry(self, kind: str, name: str) -> _Entry:
        """The registration `name` (or ``name@distribution``) resolves to."""
        self._collect()
        _check_kind(kind)
        base, at, pick = name.partition("@")
        cands = self._entries.get((kind, base), [])
        if at:
            chosen = [e for e in cands if self._info(e).matches(pick)]
            if len(chosen) == 1:
                return chosen[0]
            offered = [self._qualified(e) for e in cands]
            raise UnknownComponentError(
                f"no {kind} {base!r} from a plugin or distribution named {pick!r}; "
                f"{'it is registered as ' + str(offered) if offered else 'nobody registers it'}."
                " See `safechem-shield plugins`."
            )
        winner, refused = self._conflict((kind, base))
        if winner is not None:
            return winner
        if refused:
            options = " or ".join(repr(self._qualified(e)) for e, _ in refused)
            raise PluginError(
                f"{refused[0][1]}. Fix: name one, e.g. create({kind!r}, {options.split(' or ')[0]})"
                f' or in a config "name": {options}; or disable one with {ENV_DENY}=<plugin>.'
            )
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
