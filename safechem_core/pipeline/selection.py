"""Checkpoint selection by validation rollouts, not by NLL.

Of several checkpoints of one task (a training's snapshots, `BcRnnTrainConfig.snapshot_every`,
and its final weights; or trainings that differ in anything), keep the one whose ensemble,
acting alone, succeeds most often on validation seeds. Robomimic's trainer does the same
(rollouts every few epochs, the best success rate kept); here the validation NLL does not rank
recipes by what they do (docs/results/policy_recipe.md: the best NLL of the measured recipes
succeeded in 2 of 48 episodes).

The validation seeds must be disjoint from the calibration rollouts' and the test episodes'
seeds, or the selection reuses data the evaluation reports on; `DEFAULT_SEED` (500,000) lies
between the pipeline's calibration seeds (from 0) and its evaluation seeds (from 1,000,000).
"""

from __future__ import annotations

import shutil
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..atomic import atomic_path, check_output_file, write_json
from ..errors import ConfigError

#: first validation seed: disjoint from the pipeline's calibration (0 + i) and test seeds
DEFAULT_SEED = 500_000
#: how candidates are read unless told (`reading_of`): on the CPU, the LSTM state carried for
#: the whole episode, as the pipeline's real estimator carries it
DEFAULT_READING: dict[str, Any] = {"device": "cpu", "hidden_reset": "never"}
#: the estimator-config fields that name what is read, not how: selection reads every member
_NOT_READING = ("checkpoint", "n_members", "members")


def reading_of(estimator_config: Mapping[str, Any] | None) -> dict[str, Any]:
    """The `BcRnnEnsembleSettings` candidates are read with: `DEFAULT_READING` updated with
    `estimator_config` (a pipeline's ``estimator.config``, or only some of its fields) less its
    checkpoint and size, so a checkpoint is chosen as the pipeline will run it (its gripper
    vote, precision, readout and LSTM-state policy)."""
    out = dict(DEFAULT_READING)
    out.update({k: v for k, v in (estimator_config or {}).items() if k not in _NOT_READING})
    return out


@dataclass(frozen=True)
class CandidateScore:
    """One checkpoint's validation rollouts (ensemble alone)."""

    path: str
    content_hash: str
    epoch: int | None  # the snapshot epoch; None for a final checkpoint
    episodes: int
    successes: int
    violations: int
    mean_success_steps: float | None

    @property
    def success_rate(self) -> float:
        return self.successes / self.episodes


@dataclass(frozen=True)
class Selection:
    """The candidates' scores and the one chosen."""

    chosen: CandidateScore
    scores: list[CandidateScore]
    simulator: str
    task: str
    seeds: list[int]
    reading: dict[str, Any] | None = None  # how the candidates were read (`reading_of`)

    def as_dict(self) -> dict[str, Any]:
        return {
            "chosen": asdict(self.chosen),
            "candidates": [asdict(s) for s in self.scores],
            "simulator": self.simulator,
            "task": self.task,
            "seeds": [self.seeds[0], self.seeds[-1]] if self.seeds else [],
            "n_seeds": len(self.seeds),
            "rule": "most successes, then fewest violations, then the later candidate",
            "reading": self.reading,
            # the field that carried the gripper reading before `reading` (2026-12)
            "gripper_vote_m": (self.reading or {}).get("gripper_vote_m"),
        }


def require_checkpoint(checkpoint: str | Path) -> Path:
    """`checkpoint` as a path, refused (`ConfigError`) unless it is a file: before any rollout."""
    path = Path(checkpoint)
    if not path.is_file():
        raise ConfigError(
            f"checkpoint {str(path)!r} is not a file. Fix: pass a checkpoint written by "
            "`safechem-shield train` (with --set snapshot_every=N for snapshots)."
        )
    return path


def candidates_of(checkpoint: str | Path) -> list[Path]:
    """A training's snapshots (``<stem>.snapshots/epoch_*.pt``, oldest first) then `checkpoint`."""
    from ..ensemble.train import snapshot_dir_for

    path = require_checkpoint(checkpoint)
    snaps = snapshot_dir_for(path)
    return [*sorted(snaps.glob("epoch_*.pt")), path] if snaps.is_dir() else [path]


def score_checkpoint(
    path: str | Path,
    simulator: str,
    task: str,
    seeds: Sequence[int],
    *,
    n_envs: int = 16,
    reading: Mapping[str, Any] | None = None,
) -> CandidateScore:
    """Roll the checkpoint's ensemble alone out once per seed; count successes, violations
    (the estimator read as `reading_of(reading)` says: as the pipeline reads it)."""
    from ..ensemble.estimator import BcRnnEnsemble
    from .runner import EnsemblePolicy, run_in

    est = BcRnnEnsemble.load(path, **reading_of(reading))
    results = run_in(simulator, task, EnsemblePolicy(est), seeds, n_envs=n_envs)
    steps = [r.length for r in results if r.success]
    return CandidateScore(
        path=str(path),
        content_hash=est.content_hash,
        epoch=est.meta.get("snapshot_epoch"),
        episodes=len(results),
        successes=sum(r.success for r in results),
        violations=sum(r.violation_kind is not None for r in results),
        mean_success_steps=float(np.mean(steps)) if steps else None,
    )


def _rank(score: CandidateScore, index: int) -> tuple[int, int, int]:
    return (score.successes, -score.violations, index)


def select_by_rollouts(
    candidates: Sequence[str | Path],
    simulator: str,
    task: str,
    *,
    episodes: int = 48,
    seed: int = DEFAULT_SEED,
    n_envs: int = 16,
    reading: Mapping[str, Any] | None = None,
) -> Selection:
    """Score every candidate on the same `episodes` validation seeds (`seed + i`) and choose
    the one with the most successes (ties: fewer violations, then the later candidate, i.e.
    the longer-trained snapshot or the final weights)."""
    if not candidates:
        raise ConfigError("no candidate checkpoints to select from. Fix: pass at least one.")
    if episodes < 1:
        raise ConfigError(f"episodes={episodes}: must be >= 1. Fix: --episodes 48 or so.")
    if n_envs < 1 or seed < 0:
        raise ConfigError(
            f"n_envs={n_envs}, seed={seed}: n_envs must be >= 1 and seed >= 0. Fix: e.g. "
            f"--n-envs 16 --seed {DEFAULT_SEED}."
        )
    seeds = [seed + i for i in range(episodes)]
    scores = [
        score_checkpoint(c, simulator, task, seeds, n_envs=n_envs, reading=reading)
        for c in candidates
    ]
    best = max(range(len(scores)), key=lambda i: _rank(scores[i], i))
    return Selection(scores[best], scores, simulator, task, seeds, reading_of(reading))


def write_selection(selection: Selection, out: str | Path) -> Path:
    """Copy the chosen checkpoint to `out` (never over a candidate; atomically) and write
    ``<out stem>.selection.json`` beside it with every candidate's score. Returns `out`."""
    inputs = [Path(s.path) for s in selection.scores]
    target = check_output_file(out, inputs=inputs)
    with atomic_path(target) as tmp:
        shutil.copyfile(selection.chosen.path, tmp)
    write_json(target.with_name(target.stem + ".selection.json"), selection.as_dict())
    return target
