"""`safechem-shield demo`: the whole pipeline into one run directory, on built-in defaults.

Real components (default, lift in MuJoCo): scripted demos -> train (quick preset) -> rollouts
-> calibrate (grid) -> evaluate -> report. With ``--sim toy`` the demos and training steps are
replaced by the ``toy-risky`` estimator (no learning, no physics), which makes the same chain
run in seconds; that is what the tests use.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..workers import default_workers
from .config import EvaluationReport, PipelineConfig
from .report import build_report
from .run_dir import RunDir
from .stages import stage_calibrate, stage_evaluate, stage_rollouts

#: scripted demos per task for each training preset (`--demos` unset). quick: 150 are too few to
#: learn lift (docs/results/pipeline_demo.md); cpu: 900 lift 95 of 100 held-out episodes where
#: 450 lifted 86 (docs/results/cpu_recipe_9k/); paper: 4,000 per task, as its MimicGen data
DEMOS_FOR_PRESET: dict[str, int] = {"quick": 450, "cpu": 900, "paper": 4000}


@dataclass
class DemoSizes:
    """The demo's counts (each is a CLI flag)."""

    demos: int | None = None  # None: the preset's (`DEMOS_FOR_PRESET`)
    members: int | None = None  # None: the preset's
    epochs: int | None = None  # None: the preset's
    preset: str = "quick"
    rollouts: int = 50
    sizes: tuple[int, ...] = (1, 5)
    groups: int = 2
    episodes: int = 20
    #: validation episodes per candidate for checkpoint selection (0: keep the final weights)
    select_episodes: int = 0

    def train_overrides(self) -> dict[str, Any]:
        """The preset fields these counts replace (with selection: four snapshots, unless the
        preset keeps its own)."""
        from ..ensemble.config import train_config

        out: dict[str, Any] = {}
        if self.members is not None:
            out["n_members"] = self.members
        if self.epochs is not None:
            out["epochs"] = self.epochs
        if self.select_episodes > 0:
            base = train_config(self.preset, **out)
            if base.snapshot_every is None:
                out["snapshot_every"] = max(1, base.epochs // 4)
        return out

    def n_demos(self) -> int:
        """The scripted demos per task: `demos`, else the preset's."""
        if self.demos is not None:
            return self.demos
        return DEMOS_FOR_PRESET.get(self.preset, DEMOS_FOR_PRESET["quick"])

    def n_members(self) -> int:
        """The ensemble size the training will produce."""
        from ..ensemble.config import train_config

        return train_config(self.preset, **self.train_overrides()).n_members


def toy_config(**evaluation: Any) -> PipelineConfig:
    """The toy components end to end (``--sim toy``)."""
    return PipelineConfig.model_validate(
        {
            "simulators": ["toy"],
            "tasks": ["toy"],
            "estimator": {"name": "toy-risky", "config": {}},
            "backup": {"name": "toy", "config": {}},
            "rollouts": {"n_episodes": 60, "n_envs": 16},
            "evaluation": {
                "sizes": [1, 5],
                "n_groups": 2,
                "episodes_per_group": 20,
                "n_envs": 16,
                **evaluation,
            },
        }
    )


def real_config(
    run: RunDir,
    sims: list[str],
    tasks: list[str],
    sizes: DemoSizes,
    precision: str = "float32",
) -> PipelineConfig:
    """The trained ensemble (one checkpoint per task, run in `precision`: the estimator's
    'float32', 'bfloat16' or 'int8') with the FSM backup."""
    return PipelineConfig.model_validate(
        {
            "simulators": sims,
            "tasks": tasks,
            "estimator": {
                "name": "bc-rnn-ensemble",
                # never resetting the LSTM state beats a reset every 16 steps for the quick
                # preset's joint_delta members (docs/results/pipeline_demo.md)
                "config": {
                    "checkpoint": str(run.root / "checkpoints" / "{task}.pt"),
                    "hidden_reset": "never",
                    "precision": precision,
                },
            },
            "backup": {"name": "fsm", "config": {}},
            # an ensemble that never succeeds in its rollouts (the CPU-trained ones on
            # pick_place / insertion) is calibrated on its own demonstrations instead
            "nominal": {"source": "auto", "demos": "demos/{task}.hdf5"},
            "rollouts": {"n_episodes": sizes.rollouts, "n_envs": 16},
            "evaluation": {
                "sizes": [k for k in sizes.sizes if k <= sizes.n_members()],
                "n_groups": sizes.groups,
                "episodes_per_group": sizes.episodes,
                "n_envs": 16,
            },
            # the cells in worker processes: the same report, in half the time on 2 cores
            "executor": {"workers": default_workers()},
        }
    )


def make_demos_and_train(
    run: RunDir,
    sim: str,
    tasks: list[str],
    sizes: DemoSizes,
    say: Callable[[str], None],
    progress: bool = True,
    reading: Mapping[str, Any] | None = None,
    workers: int = 1,
) -> None:
    """Scripted demonstrations (`safechem_core.demos`, in `workers` processes; 1: in this
    one) and an ensemble per task (`safechem_core.ensemble`); existing files are kept (a
    rerun resumes). With selection the candidates are read as `reading` says (the pipeline's
    estimator config: `selection.reading_of`)."""
    from ..demos import collect_demos
    from ..ensemble.config import train_config
    from ..ensemble.train import train_ensemble

    for task in tasks:
        demos = run.root / "demos" / f"{task}.hdf5"
        ckpt = run.root / "checkpoints" / f"{task}.pt"
        final = ckpt.with_name(f"{task}.trained.pt")  # the training's own weights, with selection
        t0 = time.perf_counter()
        done_before = demos.exists() and ckpt.exists()
        if not demos.exists():
            n_demos = sizes.n_demos()
            say(f"demos: {n_demos} scripted demonstrations of {task} in {sim}")
            rep = collect_demos(
                sim, task, n_demos, demos, n_envs=16, workers=workers, progress=progress
            )  # the same file whatever the worker count
            say(f"demos: {rep.n_demos} of {rep.n_attempts} attempts in {rep.seconds:.0f} s")
        if not ckpt.exists():
            # with selection the training's final weights are one candidate among its snapshots
            trained = final if sizes.select_episodes else ckpt
            if not trained.exists():
                tcfg = train_config(sizes.preset, **sizes.train_overrides())
                say(f"train: {tcfg.n_members} members x {tcfg.epochs} epochs ({sizes.preset} "
                    "preset)")  # fmt: skip
                train_ensemble(demos, tcfg, trained, progress=progress)
            if sizes.select_episodes:
                _select(trained, ckpt, (sim, task), sizes.select_episodes, say, reading)
        if not done_before:  # a resumed run keeps the record of the run that made them
            run.record_stage(f"train:{task}", [demos, ckpt, final], time.perf_counter() - t0)


def _select(
    trained: Path,
    ckpt: Path,
    where: tuple[str, str],
    episodes: int,
    say: Callable[[str], None],
    reading: Mapping[str, Any] | None,
) -> None:
    """`ckpt` := the candidate (snapshots of `trained`, then `trained`) that succeeds most
    often alone on validation seeds disjoint from the calibration and test seeds, read as the
    pipeline's estimator reads it (`reading`)."""
    from .selection import candidates_of, select_by_rollouts, write_selection

    sim, task = where

    candidates = candidates_of(trained)
    say(f"select: {len(candidates)} candidates x {episodes} validation episodes in {sim}")
    selection = select_by_rollouts(candidates, sim, task, episodes=episodes, reading=reading)
    write_selection(selection, ckpt)
    scores = ", ".join(f"{s.successes}" for s in selection.scores)
    say(f"select: successes {scores} of {episodes}; kept {Path(selection.chosen.path).name}")


def run_demo(
    run: RunDir,
    cfg: PipelineConfig,
    *,
    say: Callable[[str], None] = print,
    progress: bool = True,
    force_progress: bool = False,
    before: Callable[[], None] | None = None,
) -> EvaluationReport:
    """rollouts -> calibrate -> evaluate -> report on `run` (after `before`, e.g. training).

    `progress` bars are drawn when stderr is a terminal, or anyway with `force_progress`."""
    from .progress_bar import Bar

    t0 = time.perf_counter()
    if before is not None:
        before()
    run.write_config(cfg, say)
    n_ro = len(cfg.simulators) * len(cfg.tasks) * len(cfg.calibration_sizes())
    bar = Bar(n_ro * cfg.rollouts.shards, "rollouts", progress, force_progress)
    stage_rollouts(run, cfg, say, bar)
    bar.close()
    stage_calibrate(run, cfg, say)
    from .evaluate import cell_specs
    from .stages import thresholds_of

    bar = Bar(
        len(cell_specs(cfg, thresholds_of(run, cfg), plan=run.plan(cfg))),
        "evaluate",
        progress,
        force_progress,
    )
    report = stage_evaluate(run, cfg, say, bar)
    bar.close()
    build_report(run)
    say(f"done in {time.perf_counter() - t0:.0f} s: {run.report}")
    return report


def summary_table(run: RunDir) -> str:
    """The success and violation tables as printed at the end of the demo."""
    tables = run.evaluation / "tables"
    out = []
    for name, title in (("success", "success rate %"), ("violations", "safety violations %")):
        p = tables / f"{name}.md"
        if p.exists():
            out.append(f"{title}\n{p.read_text(encoding='utf-8')}")
    return "\n".join(out)


def demo_dir(out: str | None) -> RunDir:
    from .run_dir import default_run_dir

    return RunDir(Path(out) if out else default_run_dir())
