"""A cell's components (simulator, estimator of size k, backup, switcher) from a `PipelineConfig`.

Two halves: *what* to build, resolved from the config (`env_spec`, `estimator_spec`,
`backup_spec`, `switcher_spec`: a `ComponentSpec` is the registered name and the final config,
small and picklable), and building it (`ComponentSpec.build`, `SwitcherSpec.build`), done where
the component runs, e.g. in a worker process. The pipeline resolves every spec once, in its
plan (`pipeline/plan.py`); `make_env` / `make_estimator` / `make_backup` / `make_switcher`
resolve and build in one call, for a caller that has no plan.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ..errors import ConfigError
from ..interfaces import BackupController, Switcher, TaskEnv, UncertaintyEstimator
from ..plugins import get_host
from ..schemas import StrictModel
from .config import PipelineConfig


def size_field(cfg: PipelineConfig) -> str:
    """The estimator config field that sets the ensemble size: the pipeline config's
    `size_field`, else the one the estimator's config model declares (a ``size_field``
    class variable naming one of its fields: ``n_members`` for the ensembles, ``n_samples``
    for a sampled policy)."""
    if cfg.size_field is not None:
        return cfg.size_field
    model = estimator_model(cfg.estimator.name)
    declared = getattr(model, "size_field", None)
    if isinstance(declared, str) and declared in model.model_fields:
        return declared
    raise ConfigError(
        f"estimator {cfg.estimator.name!r}: its config model {model.__name__} declares no "
        f"size field (size_field={declared!r}), so the sweep cannot choose its ensemble size. "
        'Fix: give the model `size_field: ClassVar[str] = "n_members"` (the field that sets '
        "M), or set size_field in the pipeline config."
    )


def estimator_model(name: str) -> type[StrictModel]:
    """The config model of a registered estimator, or of ``"module:attribute"`` (a class with
    a `config_model` attribute, built as ``cls(config_model(**config))``)."""
    if ":" not in name:
        return get_host().config_model("estimator", name)
    model = getattr(_estimator_class(name), "config_model", None)
    if not (isinstance(model, type) and issubclass(model, StrictModel)):
        raise ConfigError(
            f"estimator.name={name!r} has no `config_model` (a StrictModel subclass) to "
            "validate its config. Fix: give the class a config_model class attribute, or "
            "register it as a plugin."
        )
    return model


def _estimator_class(name: str) -> Any:
    from ..policies import resolve_factory

    return resolve_factory(name, "estimator.name")


@dataclass(frozen=True)
class ComponentSpec:
    """What to build: a component's kind, its registered name (or ``"module:attribute"`` for
    an estimator class) and its resolved config (``{task}`` filled, defaults the pipeline adds
    included). Building it resolves nothing: `build` passes `config` as it is."""

    kind: str
    name: str
    config: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """``{"name", "config"}`` (JSON-able)."""
        return {"name": self.name, "config": dict(self.config)}

    def build(self, **runtime: Any) -> Any:
        """The component, with `runtime` arguments (a simulator's ``n_envs``) beside `config`."""
        conf = {**self.config, **runtime}
        if self.kind == "estimator" and ":" in self.name:  # the user's own class by import path
            from ..schemas import validate_model

            model = validate_model(estimator_model(self.name), conf, source="estimator")
            return _estimator_class(self.name)(model)
        return get_host().create(self.kind, self.name, **conf)


@dataclass(frozen=True)
class SwitcherSpec:
    """The configured switcher: `config` (the pipeline's ``min_components`` / ``latch`` under
    the switcher's own config) and the `fields` its config model declares; `build` lays the
    grid's chosen settings over `config` and passes only the declared fields."""

    name: str
    config: dict[str, Any]
    fields: tuple[str, ...]

    def build(self, settings: dict[str, Any] | None = None) -> Switcher:
        merged = {**self.config, **(settings or {})}
        sw: Switcher = get_host().create(
            "switcher", self.name, **{k: v for k, v in merged.items() if k in self.fields}
        )
        return sw


def env_spec(cfg: PipelineConfig, simulator: str, task: str) -> ComponentSpec:
    """The simulator for `task` (config: `simulator_config[simulator]`, and the pipeline's
    `max_episode_steps` unless that sets its own); ``n_envs`` is given to `build`."""
    extra: dict[str, Any] = dict(cfg.simulator_config.get(simulator, {}))
    if cfg.max_episode_steps is not None:
        extra.setdefault("max_episode_steps", cfg.max_episode_steps)
    return ComponentSpec("simulator", simulator, {"task": task, **extra})


def estimator_config(
    cfg: PipelineConfig, simulator: str, task: str, size: int, field: str | None = None
) -> dict[str, Any]:
    """The resolved estimator config of a size-`size` ensemble for `task` (`field`: the size
    field, when the caller has resolved it already; else `size_field`)."""
    conf = cfg.estimator.resolved(task, simulator)
    conf[field if field is not None else size_field(cfg)] = size
    return conf


def estimator_spec(
    cfg: PipelineConfig, simulator: str, task: str, size: int, field: str | None = None
) -> ComponentSpec:
    """The first `size` members of the configured ensemble."""
    conf = estimator_config(cfg, simulator, task, size, field)
    return ComponentSpec("estimator", cfg.estimator.name, conf)


def backup_spec(cfg: PipelineConfig, simulator: str, task: str) -> ComponentSpec:
    """The backup controller of `simulator` (its config's ``task`` set where it has one)."""
    ref = cfg.backup_for(simulator)
    conf = ref.resolved(task, simulator)
    model = get_host().config_model("backup", ref.name)
    if "task" in model.model_fields:
        conf.setdefault("task", task)
    return ComponentSpec("backup", ref.name, conf)


def switcher_spec(cfg: PipelineConfig) -> SwitcherSpec:
    """The configured switcher, with the pipeline's ``min_components`` / ``latch`` where it
    has such fields (a switcher without them, e.g. ``progress``, gets only what it declares)."""
    ref = cfg.switcher
    fields = get_host().config_model("switcher", ref.name).model_fields
    merged: dict[str, Any] = {"min_components": cfg.grid.min_components, "latch": cfg.latch}
    merged.update(ref.config)
    return SwitcherSpec(ref.name, merged, tuple(fields))


def make_env(cfg: PipelineConfig, simulator: str, task: str, n_envs: int) -> TaskEnv:
    """The simulator for `task` with `n_envs` envs (config: `simulator_config[simulator]`)."""
    env: TaskEnv = env_spec(cfg, simulator, task).build(n_envs=n_envs)
    return env


def make_estimator(
    cfg: PipelineConfig, simulator: str, task: str, size: int
) -> UncertaintyEstimator:
    """The first `size` members of the configured ensemble."""
    est: UncertaintyEstimator = estimator_spec(cfg, simulator, task, size).build()
    return est


def make_backup(cfg: PipelineConfig, simulator: str, task: str) -> BackupController:
    """The backup controller of `simulator`."""
    backup: BackupController = backup_spec(cfg, simulator, task).build()
    return backup


def make_switcher(cfg: PipelineConfig, settings: dict[str, Any] | None = None) -> Switcher:
    """The configured switcher (`switcher_spec`) with the grid's chosen `settings` over its
    config."""
    return switcher_spec(cfg).build(settings)
