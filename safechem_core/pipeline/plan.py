"""The pipeline's plan: its config resolved once, before any stage runs.

`Plan.from_config(cfg, run)` resolves, per simulator and task, the simulator, the backup and,
per ensemble size, the estimator config (with the size field); the switcher; the artifact
paths in the run directory; the hash that marks a rollouts file current; and the sha256 of
the input files the components read (checkpoints). The stages (`pipeline/stages.py`) and the
steps under them (`rollouts`, `calibrate`, `evaluate`) read what they need from it and never
resolve the config again; worker processes get the specs they build from (`ComponentSpec`,
small and picklable), not the config. `RunDir.plan` builds it for a run (once per command);
`RunDir.write_config` records the plan of the run's config as ``RUN/plan.json``
(`Plan.as_dict`).

What the plan cannot know at the start stays with the stage that makes it: the thresholds'
content (calibration writes them) is read when the evaluation's cells are laid out.

The hashes are the ones the run directory has always recorded, computed the same way
(`rollouts_hash`, a cell's ``config_hash`` in `evaluate.cell_specs`): a run written before the
plan existed resumes without recomputing anything.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..datasets import file_sha256
from ..errors import ConfigError
from . import components
from .components import ComponentSpec, SwitcherSpec
from .config import PipelineConfig, config_hash, pipeline_hash

if TYPE_CHECKING:
    from .run_dir import RunDir

#: ``plan.json``'s layout; bumped when a key changes meaning
PLAN_VERSION = 1


@dataclass(frozen=True)
class Artifacts:
    """Where a calibrated size's files live in the run directory."""

    rollouts: Path  # RUN/rollouts/<sim>/<task>/m<k>.hdf5
    calibration: Path  # RUN/calibration/<sim>/<task>/m<k>/
    thresholds: Path  # .../thresholds.json


@dataclass(frozen=True)
class SizePlan:
    """One (simulator, task, ensemble size).

    Attributes:
        estimator: the size-`size` estimator, its config with the size field set.
        rollouts_hash: what marks its rollouts file current (calibrated sizes, M >= 2; None
            for M = 1, which has no variance to calibrate).
        artifacts: its files in the run (calibrated sizes of a plan made for a run).
    """

    simulator: str
    task: str
    size: int
    estimator: ComponentSpec
    rollouts_hash: str | None = None
    artifacts: Artifacts | None = None

    @property
    def calibrated(self) -> bool:
        return self.rollouts_hash is not None

    def files(self) -> Artifacts:
        """`artifacts`, or a `ConfigError` for a size that has none in this plan."""
        if self.artifacts is None:
            raise ConfigError(
                f"{self.simulator}/{self.task} M={self.size} has no rollouts or calibration "
                "files in this plan (M = 1, or a plan made without a run directory). Fix: "
                "build the plan with the run (`RunDir.plan(cfg)`)."
            )
        return self.artifacts


@dataclass(frozen=True)
class TaskPlan:
    """One (simulator, task): its simulator and backup, and its sizes (the evaluation's).

    `backup_ref` is the configured backup as written (``{task}`` unfilled): a cell's
    config hash has always covered that form, so it is kept beside the resolved `backup`.
    """

    simulator: str
    task: str
    env: ComponentSpec
    backup: ComponentSpec
    backup_ref: dict[str, Any]
    sizes: dict[int, SizePlan]


@dataclass(frozen=True)
class Plan:
    """The whole run's resolved components, paths and hashes (see the module docstring).

    Attributes:
        config: the config it was made from (counts, seeds, executor settings: read as they
            are, nothing there needs resolving).
        config_hash: `pipeline_hash` of the config (the manifest's), which `RunDir.plan` keys
            its cached plan by.
        tasks: per (simulator, task), in the config's order (simulators outer).
        switcher: the configured switcher.
        inputs: input file -> sha256 (files named by a component's config, e.g. checkpoints;
            hashed only for a plan made for a run, which records them in its manifest).
        run_root / evaluation: the run directory and its evaluation folder (None without one).
    """

    config: PipelineConfig
    config_hash: str
    tasks: tuple[TaskPlan, ...]
    switcher: SwitcherSpec
    inputs: dict[str, str] = field(default_factory=dict)
    run_root: Path | None = None
    evaluation: Path | None = None

    @classmethod
    def from_config(cls, cfg: PipelineConfig, run: RunDir | None = None) -> Plan:
        """Resolve `cfg` once: every component spec, artifact path and hash the stages use."""
        size_key = components.size_field(cfg)
        tasks = tuple(
            task_plan(cfg, sim, task, run, size_key) for sim in cfg.simulators for task in cfg.tasks
        )
        files = input_files(cfg)
        return cls(
            config=cfg,
            config_hash=pipeline_hash(cfg),
            tasks=tasks,
            switcher=components.switcher_spec(cfg),
            inputs={str(p): file_sha256(p) for p in files} if run is not None else {},
            run_root=run.root if run is not None else None,
            evaluation=run.evaluation if run is not None else None,
        )

    # ------------------------------------------------------------------ lookups

    def task(self, simulator: str, task: str) -> TaskPlan:
        for tp in self.tasks:
            if tp.simulator == simulator and tp.task == task:
                return tp
        raise ConfigError(
            f"{simulator}/{task} is not in this plan (simulators {self.config.simulators}, "
            f"tasks {self.config.tasks}). Fix: plan the config that names it."
        )

    def size(self, simulator: str, task: str, size: int) -> SizePlan:
        tp = self.task(simulator, task)
        if size not in tp.sizes:
            raise ConfigError(
                f"M={size} is not among the planned sizes {sorted(tp.sizes)} of "
                f"{simulator}/{task}. Fix: add it to evaluation.sizes."
            )
        return tp.sizes[size]

    def has(self, simulator: str, task: str, size: int) -> bool:
        return any(
            tp.simulator == simulator and tp.task == task and size in tp.sizes for tp in self.tasks
        )

    def calibrated(self, simulators: list[str] | None = None) -> Iterator[SizePlan]:
        """The sizes that get rollouts and thresholds (M >= 2), simulator, task, size order
        (of `simulators` only, when given)."""
        for tp in self.tasks:
            if simulators is None or tp.simulator in simulators:
                yield from (sp for sp in tp.sizes.values() if sp.calibrated)

    def as_dict(self) -> dict[str, Any]:
        """The plan as JSON (``RUN/plan.json``): per simulator / task / size what is built
        and where its files are; the inputs' sha256."""
        root = self.run_root

        def rel(p: Path) -> str:
            return _rel(p, root) if root is not None else str(p)

        return {
            "plan_version": PLAN_VERSION,
            "config_hash": self.config_hash,
            "switcher": {"name": self.switcher.name, "config": dict(self.switcher.config)},
            "inputs": dict(self.inputs),
            "cells": rel(self.evaluation / "cells") if self.evaluation is not None else None,
            "tasks": [
                {
                    "simulator": tp.simulator,
                    "task": tp.task,
                    "env": tp.env.as_dict(),
                    "backup": tp.backup.as_dict(),
                    "sizes": [_size_dict(sp, rel) for sp in tp.sizes.values()],
                }
                for tp in self.tasks
            ],
        }


def _size_dict(sp: SizePlan, rel: Any) -> dict[str, Any]:
    out: dict[str, Any] = {"size": sp.size, "estimator": sp.estimator.as_dict()}
    if sp.rollouts_hash is not None:
        out["rollouts_hash"] = sp.rollouts_hash
    if sp.artifacts is not None:
        out["rollouts"] = rel(sp.artifacts.rollouts)
        out["calibration"] = rel(sp.artifacts.calibration)
        out["thresholds"] = rel(sp.artifacts.thresholds)
    return out


def _rel(p: Path, root: Path) -> str:
    try:
        return str(p.relative_to(root))
    except ValueError:
        return str(p)


# ---------------------------------------------------------------------------- resolving


def task_plan(
    cfg: PipelineConfig,
    simulator: str,
    task: str,
    run: RunDir | None = None,
    size_key: str | None = None,
) -> TaskPlan:
    """One (simulator, task) of `cfg` resolved: its simulator, its backup and every size of
    the evaluation (`size_key`: the estimator's size field, when already resolved)."""
    key = size_key if size_key is not None else components.size_field(cfg)
    return TaskPlan(
        simulator=simulator,
        task=task,
        env=components.env_spec(cfg, simulator, task),
        backup=components.backup_spec(cfg, simulator, task),
        backup_ref=cfg.backup_for(simulator).model_dump(mode="json"),
        sizes={k: size_plan(cfg, simulator, task, k, run, key) for k in cfg.evaluation.sizes},
    )


def size_plan(
    cfg: PipelineConfig,
    simulator: str,
    task: str,
    size: int,
    run: RunDir | None = None,
    size_key: str | None = None,
) -> SizePlan:
    """One (simulator, task, size) of `cfg` resolved (for a caller with no plan, e.g.
    `collect_rollouts` called on its own: the same entry `Plan.from_config` makes)."""
    est = components.estimator_spec(cfg, simulator, task, size, size_key)
    if size < 2:  # one member has no variance: never calibrated
        return SizePlan(simulator, task, size, est)
    files = None
    if run is not None:
        cal = run.calibration(simulator, task, size)
        files = Artifacts(run.rollouts(simulator, task, size), cal, cal / "thresholds.json")
    return SizePlan(
        simulator, task, size, est, rollouts_hash(cfg, simulator, task, size, est), files
    )


def rollouts_hash(
    cfg: PipelineConfig,
    simulator: str,
    task: str,
    size: int,
    estimator: ComponentSpec | None = None,
) -> str:
    """The hash of every setting that determines a rollouts file (stored in it as
    ``data.attrs['pipeline_hash']``; a file with the same hash is current and kept).
    `estimator`: its resolved spec, when the caller has it."""
    est = estimator or components.estimator_spec(cfg, simulator, task, size)
    r = cfg.rollouts
    return config_hash(
        {
            "seeds": [r.seed, r.n_episodes],
            "simulator": simulator,
            "task": task,
            "size": size,
            "estimator": [est.name, est.config],
            "sim": cfg.simulator_config.get(simulator, {}),
            "max_steps": cfg.max_episode_steps,
        }
    )


def input_files(cfg: PipelineConfig) -> list[Path]:
    """Files the components read (e.g. checkpoints): every config string naming a file."""
    refs = [cfg.estimator, cfg.backup, *cfg.backup_by_simulator.values()]
    out = []
    for sim in cfg.simulators:
        for task in cfg.tasks:
            for ref in refs:
                for value in ref.resolved(task, sim).values():
                    if isinstance(value, str) and Path(value).is_file():
                        out.append(Path(value))
    return sorted(set(out))
