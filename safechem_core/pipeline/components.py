"""Building a cell's components (simulator, estimator of size k, backup) from a `PipelineConfig`."""

from __future__ import annotations

from typing import Any

from ..errors import ConfigError
from ..interfaces import BackupController, Switcher, TaskEnv, UncertaintyEstimator
from ..plugins import get_host
from ..schemas import StrictModel
from .config import PipelineConfig


def size_field(cfg: PipelineConfig) -> str:
    """The estimator config field that sets the ensemble size (first k members)."""
    if cfg.size_field is not None:
        return cfg.size_field
    fields = estimator_model(cfg.estimator.name).model_fields
    for name in SIZE_FIELDS:
        if name in fields:
            return name
    raise ConfigError(
        f"estimator {cfg.estimator.name!r} has none of the config fields {list(SIZE_FIELDS)}, "
        "so the sweep cannot choose its ensemble size. Fix: set size_field in the pipeline "
        "config."
    )


#: the config fields that set an estimator's size, in the order they are looked for (the
#: ensemble's first k members, a policy ensemble's members, a sampled policy's samples)
SIZE_FIELDS: tuple[str, ...] = ("members", "n_members", "n_samples")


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
