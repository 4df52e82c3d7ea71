"""Building a cell's components (simulator, estimator of size k, backup) from a `PipelineConfig`."""

from __future__ import annotations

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


def make_env(cfg: PipelineConfig, simulator: str, task: str, n_envs: int) -> TaskEnv:
    """The simulator for `task` with `n_envs` envs (config: `simulator_config[simulator]`)."""
    extra: dict[str, Any] = dict(cfg.simulator_config.get(simulator, {}))
    if cfg.max_episode_steps is not None:
        extra.setdefault("max_episode_steps", cfg.max_episode_steps)
    env: TaskEnv = get_host().create("simulator", simulator, task=task, n_envs=n_envs, **extra)
    return env


def estimator_config(cfg: PipelineConfig, simulator: str, task: str, size: int) -> dict[str, Any]:
    """The resolved estimator config of a size-`size` ensemble for `task`."""
    conf = cfg.estimator.resolved(task, simulator)
    conf[size_field(cfg)] = size
    return conf


def make_estimator(
    cfg: PipelineConfig, simulator: str, task: str, size: int
) -> UncertaintyEstimator:
    """The first `size` members of the configured ensemble."""
    conf = estimator_config(cfg, simulator, task, size)
    if ":" in cfg.estimator.name:  # the user's own class by import path
        from ..schemas import validate_model

        model = validate_model(estimator_model(cfg.estimator.name), conf, source="estimator")
        est: UncertaintyEstimator = _estimator_class(cfg.estimator.name)(model)
        return est
    est = get_host().create("estimator", cfg.estimator.name, **conf)
    return est


def make_backup(cfg: PipelineConfig, simulator: str, task: str) -> BackupController:
    """The backup controller of `simulator`."""
    ref = cfg.backup_for(simulator)
    conf = ref.resolved(task, simulator)
    model = get_host().config_model("backup", ref.name)
    if "task" in model.model_fields:
        conf.setdefault("task", task)
    backup: BackupController = get_host().create("backup", ref.name, **conf)
    return backup


def make_switcher(cfg: PipelineConfig, settings: dict[str, Any] | None = None) -> Switcher:
    """The configured switcher: its config, with the grid's chosen `settings` over it, and the
    pipeline's ``min_components`` / ``latch`` where it has such fields (a switcher without
    them, e.g. ``progress``, gets only what it declares)."""
    host = get_host()
    ref = cfg.switcher
    fields = host.config_model("switcher", ref.name).model_fields
    merged: dict[str, Any] = {"min_components": cfg.grid.min_components, "latch": cfg.latch}
    merged.update(ref.config)
    merged.update(settings or {})
    sw: Switcher = host.create(
        "switcher", ref.name, **{k: v for k, v in merged.items() if k in fields}
    )
    return sw
