"""Hook specifications: the whole plugin author's reference.

A plugin is any importable module (or object) with functions marked ``@hookimpl`` whose names
match the specs below, declared in the ``safechem`` entry-point group of its distribution::

    [project.entry-points.safechem]
    myplugin = "my_package.plugin"

The SDK imports each entry point inside a guard (one broken plugin never stops the others),
then calls its hooks. ``SAFECHEM_PLUGINS=a,b`` loads only those entry points;
``SAFECHEM_DISABLE_PLUGINS=c`` skips some.

Names:

* the core's own names (``kde``, ``peak-window``, ``toy``, ...) are reserved: a plugin that
  registers one is listed as an error and ignored (it can never replace the built-in by
  loading first); the entry-point name ``core`` is reserved too;
* when two plugins register the same name, ``create(kind, name)`` refuses the bare name and
  names both distributions; pick one as ``"name@distribution"`` (or ``"name@plugin"``, the
  entry point's name), in Python (``create("switcher", "echo@my-dist")``) or in a config's
  ``name`` field (``{"name": "echo@my-dist"}``);
* a function marked ``@hookimpl`` whose name is no hook below (a misspelling), a
  ``safechem_*`` function without the marker, and a hook whose arguments differ from its
  spec are reported by ``safechem-shield plugins``; ``safechem-shield plugins --check``
  exits 1 when anything is broken, for a plugin's CI.
"""

from __future__ import annotations

from typing import Any, Protocol

import pluggy

PROJECT = "safechem"
hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)


class RegisterFn(Protocol):
    """The callback a plugin's `safechem_register` hook receives."""

    def __call__(
        self,
        *,
        kind: str,
        name: str,
        factory: Any,
        config: Any = None,
        description: str = "",
        hint: str | None = None,
    ) -> None: ...


@hookspec
def safechem_register(register: RegisterFn) -> None:
    """Register the components this plugin provides.

    Called once per plugin when the SDK first needs the registry. Call
    ``register(kind=..., name=..., factory=..., config=..., description=..., hint=...)`` once per
    component:

    * ``kind``: ``"simulator"`` (a `TaskEnv`), ``"estimator"`` (an `UncertaintyEstimator`),
      ``"calibrator"`` (a `ThresholdCalibrator`), ``"switcher"`` (a `Switcher`) or
      ``"backup"`` (a `BackupController`).
    * ``name``: unique within the kind, e.g. ``"mujoco"``; lower case, ``[a-z0-9_-]``.
    * ``factory``: a ``"module:attr"`` string (preferred: imported only when the component is
      first created, so listing plugins never imports torch or a simulator), or a callable.
      It is called as ``factory(config)`` with a validated instance of ``config``.
    * ``config``: a pydantic model class (subclass `safechem_core.schemas.StrictModel`;
      simulators subclass `SimulatorConfig`). ``safechem_core.create(kind, name, **kw)``
      validates ``kw`` with it. Default: no settings.
    * ``hint``: what to install if the factory's import fails, e.g.
      ``"pip install 'safechem-shield[mujoco]'"``.

    The core validates every registration; an invalid one is listed with ``status: "error"``
    by ``safechem-shield plugins`` and the plugin's other registrations still count.
    """
