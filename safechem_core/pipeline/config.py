"""Pydantic models of the pipeline: its resolved config and the reports it writes.

`PipelineConfig` is everything a run needs (components, counts, seeds, executor); it is written
into the run directory resolved, so a run can be repeated exactly. The reports
(`CalibrationReport`, `CellResult`, `EvaluationReport`, `ComparisonReport`) are the JSON
artifacts; their schemas are exported to spec/schemas/.
"""

from __future__ import annotations

import hashlib
import json
from typing import Any, Literal

from pydantic import Field, field_validator, model_validator

from ..schemas import StrictModel
from ..thresholds import EstimatorKeyed
from .names import QuantileList, QuantileRow, legacy_names

#: the paper's quantiles (SAFE-CHEM Experiment II) and its grid (Table "cal_switching_logic")
DEFAULT_QUANTILES: tuple[float, ...] = (0.90, 0.95, 0.99)
PAPER_WINDOWS: tuple[int, ...] = (8, 9, 10)
PAPER_N_PEAKS: tuple[int, ...] = tuple(range(1, 11))
#: the paper's ensemble sizes (Experiment I)
PAPER_SIZES: tuple[int, ...] = (1, 5, 10, 15)


def config_hash(data: Any) -> str:
    """sha256 of the canonical JSON of `data` (sorted keys, no whitespace)."""
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def pipeline_hash(cfg: PipelineConfig) -> str:
    """`config_hash` of the whole config (the manifest's, `Plan.config_hash`), computed with
    ``evaluation.quantiles`` under its old name ``thresholds``: runs recorded the hash before
    the rename, and a resumed one must find its manifest and plan current."""
    return config_hash(legacy_names(cfg.model_dump(mode="json")))


class ComponentRef(StrictModel):
    """A registered component by name plus its config.

    String values in `config` may contain ``{task}`` and ``{simulator}``; they are filled per
    cell (e.g. ``checkpoint: "run/checkpoints/{task}.pt"``).
    """

    name: str = Field(description="registered name, e.g. 'bc-rnn-ensemble', 'fsm', 'toy'")
    config: dict[str, Any] = Field(default_factory=dict, description="the component's config")

    def resolved(self, task: str, simulator: str) -> dict[str, Any]:
        """`config` with ``{task}`` / ``{simulator}`` filled in string values."""
        out: dict[str, Any] = {}
        for key, value in self.config.items():
            if isinstance(value, str):
                value = value.replace("{task}", task).replace("{simulator}", simulator)
            out[key] = value
        return out


class RolloutSettings(StrictModel):
    """The ensemble acting alone, for calibration."""

    n_episodes: int = Field(50, ge=1, description="episodes per task, simulator and size")
    seed: int = Field(0, ge=0, description="episode i uses seed `seed + i`")
    n_envs: int = Field(16, ge=1, le=4096, description="envs stepped together")
    shards: int = Field(1, ge=1, description="split each rollout set into this many tasks")


class GridSettings(StrictModel):
    """The switching-logic grid search (paper: w in {8, 9, 10}, n_peaks in 1..10, theta_0.90)."""

    windows: list[int] = Field(
        default_factory=lambda: list(PAPER_WINDOWS), min_length=1, description="'window' values"
    )
    n_peaks: list[int] = Field(
        default_factory=lambda: list(PAPER_N_PEAKS), min_length=1, description="'n_peaks' values"
    )
    values: dict[str, list[Any]] = Field(
        default_factory=dict,
        description="values of other grid settings a switcher declares, e.g. {'stall_s': [2, 3]}",
    )
    quantile: float = Field(0.90, gt=0.0, lt=1.0, description="theta_q the grid detects with")
    min_components: int = Field(3, ge=1, description="paper: more than two components")

    @field_validator("windows", "n_peaks")
    @classmethod
    def _positive(cls, v: list[int]) -> list[int]:
        if any(x < 0 for x in v) or len(set(v)) != len(v):
            raise ValueError(f"{v}: values must be distinct and >= 0")
        return sorted(v)


class NominalSettings(StrictModel):
    """Where calibration takes its nominal (in-distribution) variances from.

    The paper fits the thresholds to the successful rollouts. An ensemble that never succeeds
    in its calibration rollouts leaves nothing to fit (the hybrid rows would be ``n/c``);
    ``demos`` (or ``auto`` below `min_success` successes) then replays the demonstrations
    through the ensemble (teacher-forced: the members see the demonstrated observations) and
    fits the thresholds to those variances; the grid search counts a firing on a demonstration
    as a false alarm. Not the paper's procedure: `CalibrationReport.nominal_source` says which.
    """

    source: Literal["rollouts", "demos", "auto"] = Field(
        "rollouts",
        description="'rollouts' (the paper), 'demos', or 'auto' (demos when fewer than "
        "min_success rollouts succeeded)",
    )
    demos: str | None = Field(
        None,
        description="robomimic demos file, '{task}' filled; relative to the run directory",
    )
    min_success: int = Field(3, ge=1, description="auto: the successes rollouts need")
    max_demos: int = Field(64, ge=1, description="demos replayed (the valid split first)")

    @model_validator(mode="after")
    def _demos_named(self) -> NominalSettings:
        if self.source != "rollouts" and not self.demos:
            raise ValueError(
                f"source={self.source!r} needs the demos file: set nominal.demos, e.g. "
                "'demos/{task}.hdf5'"
            )
        return self


#: a sweep row: the ensemble alone, the shield, the backup alone, the matched random trigger,
#: the progress-timeout switcher
Mode = Literal["ensemble", "hybrid", "backup", "random", "progress"]


def _default_quantiles() -> list[float | Literal["none"]]:
    return ["none", *DEFAULT_QUANTILES]


class EvaluationSettings(QuantileList):
    """The shielded evaluation sweep (paper: sizes 1/5/10/15, 3 x 100 episodes per cell)."""

    sizes: list[int] = Field(default_factory=lambda: list(PAPER_SIZES), min_length=1)
    quantiles: list[float | Literal["none"]] = Field(
        default_factory=_default_quantiles,
        description="'none' (ensemble alone) and quantiles q of the calibrated theta_q (older "
        "configs call it thresholds)",
    )
    n_groups: int = Field(3, ge=1, description="seed groups (mean +- sd over groups)")
    episodes_per_group: int = Field(100, ge=1)
    seed: int = Field(1_000_000, ge=0, description="group g, episode i: seed + g * n + i")
    n_envs: int = Field(16, ge=1, le=4096)
    backup_only: bool = Field(True, description="add the backup-only baseline row")
    n_traces: int = Field(3, ge=0, description="episodes of group 0 whose sigma2 is kept")
    random_trigger: bool = Field(
        True,
        description="add, per hybrid row, the random trigger matched to its intervention rate "
        "and switch times (the shield's switch steps permuted over the same seeds)",
    )
    progress_baseline: ComponentRef | None = Field(
        default_factory=lambda: ComponentRef(name="progress"),
        description="switcher of the progress-timeout baseline row per calibrated size (None: "
        "no such row)",
    )

    @field_validator("sizes")
    @classmethod
    def _sizes(cls, v: list[int]) -> list[int]:
        if any(k < 1 for k in v) or len(set(v)) != len(v):
            raise ValueError(f"sizes {v}: must be distinct and >= 1")
        return sorted(v)


class ExecutorSettings(StrictModel):
    """Where sweep cells and rollout shards run."""

    kind: Literal["local", "ray"] = "local"
    workers: int = Field(0, ge=0, description="local processes; 0: in this process, serially")
    start_method: Literal["spawn", "fork", "forkserver"] = "spawn"
    address: str | None = Field(None, description="Ray cluster address (None: a local Ray)")
    retries: int = Field(1, ge=0, description="reruns of tasks whose worker died")
    ray_num_cpus: int | None = Field(None, ge=1, description="CPUs of a local Ray")
    connect_timeout_s: float = Field(
        30.0, gt=0.0, le=600.0, description="give up on an unreachable Ray address after this"
    )


class PipelineConfig(StrictModel):
    """Everything one pipeline run needs; stored resolved in the run directory."""

    schema_version: Literal[1] = 1
    simulators: list[str] = Field(default_factory=lambda: ["toy"], min_length=1)
    tasks: list[str] = Field(default_factory=lambda: ["toy"], min_length=1)
    simulator_config: dict[str, dict[str, Any]] = Field(
        default_factory=dict, description="simulator name -> extra config fields"
    )
    max_episode_steps: int | None = Field(None, ge=1, description="None: the task's own")
    estimator: ComponentRef = Field(default_factory=lambda: ComponentRef(name="toy-risky"))
    size_field: str | None = Field(
        None,
        description="the estimator config field for the ensemble size (None: the one its "
        "config model declares as its size_field class variable, e.g. 'n_members', or "
        "'n_samples' for a sampled policy)",
    )
    backup: ComponentRef = Field(default_factory=lambda: ComponentRef(name="toy"))
    backup_by_simulator: dict[str, ComponentRef] = Field(
        default_factory=dict, description="simulator -> backup, overriding `backup`"
    )
    switcher: ComponentRef = Field(
        default_factory=lambda: ComponentRef(name="peak-window"),
        description="the switcher and its config (a bare name is accepted); the grid searches "
        "the settings it declares (`Switcher.grid_settings`), the rest come from this config",
    )
    calibrator: ComponentRef = Field(default_factory=lambda: ComponentRef(name="kde"))
    quantiles: list[float] = Field(default_factory=lambda: list(DEFAULT_QUANTILES))
    components: list[int] = Field(default_factory=lambda: list(range(7)))
    latch: bool = True
    rollouts: RolloutSettings = Field(default_factory=RolloutSettings)
    grid: GridSettings = Field(default_factory=GridSettings)
    nominal: NominalSettings = Field(default_factory=NominalSettings)
    evaluation: EvaluationSettings = Field(default_factory=EvaluationSettings)
    executor: ExecutorSettings = Field(default_factory=ExecutorSettings)

    @model_validator(mode="after")
    def _consistent(self) -> PipelineConfig:
        if self.grid.quantile not in self.quantiles:
            raise ValueError(
                f"grid.quantile={self.grid.quantile} is not among quantiles {self.quantiles}"
            )
        for q in self.evaluation.quantiles:
            if q != "none" and q not in self.quantiles:
                raise ValueError(
                    f"evaluation quantile {q} is not among quantiles {self.quantiles}; add it there"
                )
        return self

    @field_validator("switcher", mode="before")
    @classmethod
    def _switcher_by_name(cls, v: Any) -> Any:
        return {"name": v, "config": {}} if isinstance(v, str) else v

    @model_validator(mode="after")
    def _held_out(self) -> PipelineConfig:
        # the detector metrics are computed on the evaluation's ensemble-alone episodes: their
        # seeds must not be the calibration rollouts' (that would reuse calibration data)
        r, ev = self.rollouts, self.evaluation
        cal = (r.seed, r.seed + r.n_episodes)
        test = (ev.seed, ev.seed + ev.n_groups * ev.episodes_per_group)
        if cal[0] < test[1] and test[0] < cal[1]:
            raise ValueError(
                f"calibration rollout seeds {cal[0]}..{cal[1] - 1} overlap the evaluation seeds "
                f"{test[0]}..{test[1] - 1}; the detector is tested on the evaluation episodes, "
                "so they must be held out. Fix: move rollouts.seed or evaluation.seed apart"
            )
        return self

    def backup_for(self, simulator: str) -> ComponentRef:
        """The backup controller used in `simulator`."""
        return self.backup_by_simulator.get(simulator, self.backup)

    def calibration_sizes(self) -> list[int]:
        """Sizes that get calibrated: M >= 2 (one member has zero variance)."""
        return [k for k in self.evaluation.sizes if k >= 2]


# ------------------------------------------------------------------------------ reports


class GridCell(StrictModel):
    """One cell of the calibration grid: values of the switcher's grid settings."""

    window: int | None = None
    n_peaks: int | None = None
    settings: dict[str, Any] = Field(
        default_factory=dict, description="the switcher's grid settings in this cell"
    )
    detection_rate: float = Field(description="detected failed episodes / failed episodes")
    false_alarm_rate: float = Field(description="detected successful / successful episodes")
    f1: float
    true_positives: int
    false_positives: int
    false_negatives: int
    lead_time_steps: float | None = Field(
        None,
        description="mean steps from the first firing to the failure event (detected "
        "failures); None when no failure was detected",
    )
    lead_time_violation_steps: float | None = Field(
        None, description="the same over safety violations only"
    )
    pre_emptive_fraction: float | None = Field(
        None, description="share of detected failures where the switch fired before the event"
    )


class CalibrationReport(EstimatorKeyed):
    """What `calibrate` found for one simulator, task and ensemble size."""

    simulator: str
    task: str
    size: int
    rollouts: str = Field(description="the rollouts file (relative to the run directory)")
    rollouts_sha256: str
    estimator_key: str | None = Field(
        description="the identity key of the estimator the rollouts came from (older reports "
        "call it checkpoint_hash)"
    )
    n_episodes: int
    n_success: int
    n_failed: int
    n_violations: int
    thresholds: str = Field(description="the thresholds file (relative)")
    thresholds_sha256: str
    grid_quantile: float
    min_components: int
    grid: list[GridCell]
    nominal_source: Literal["rollouts", "demos"] = Field(
        "rollouts", description="what the thresholds were fitted on (`NominalSettings`)"
    )
    n_nominal_demos: int = Field(0, description="demonstrations replayed (source 'demos')")
    nominal_demos: str | None = Field(None, description="their file (relative to the run)")
    nominal_demos_sha256: str | None = None
    window: int | None = Field(None, description="the chosen window (peak-window)")
    n_peaks: int | None = Field(None, description="the chosen n_peaks (peak-window)")
    switcher: str = Field("peak-window", description="the switcher the grid was run for")
    settings: dict[str, Any] = Field(
        default_factory=dict, description="the chosen cell's grid settings"
    )
    chosen_f1: float


class Stat(StrictModel):
    """mean +- sd over seed groups (sd with ddof=1; 0 for one group; None if undefined)."""

    mean: float | None
    sd: float | None
    n: int = Field(description="groups that had a value")


class CellResult(QuantileRow):
    """One sweep cell: one seed group of one (simulator, task, size, quantile) row."""

    cell_id: str
    config_hash: str
    simulator: str
    task: str
    mode: Mode
    size: int | None
    quantile: float | Literal["none"] | None
    group: int
    seeds: list[int]
    thresholds_sha256: str | None = None
    window: int | None = None
    n_peaks: int | None = None
    n_episodes: int
    success: list[bool]
    violation_kind: list[str | None]
    switched: list[bool]
    switch_step: list[int]
    length: list[int]
    fault: list[str | None]
    traces: list[dict[str, Any]] = Field(
        default_factory=list, description="a few episodes: seed, sigma2 (T, A), switch_step"
    )
    wall_s: float = 0.0


class RowSummary(QuantileRow):
    """One table row: a (simulator, task, mode, size, quantile) aggregated over groups."""

    simulator: str
    task: str
    mode: Mode
    size: int | None
    quantile: float | Literal["none"] | None
    groups: int
    episodes: int
    success_rate: Stat
    violation_rate: Stat
    violation_by_kind: dict[str, Stat]
    intervention_rate: Stat
    mean_switch_step: Stat
    completion_time_s: Stat
    missing_groups: list[int] = Field(default_factory=list)


class DetectorMetrics(QuantileRow):
    """How well one detector separates failing from successful held-out episodes.

    Test episodes: the evaluation's ensemble-alone episodes of this size (seeds disjoint from
    the calibration rollouts). Positive: the episode failed. Episode score: the highest value
    of the detector's per-step statistic over the episode (`score` below); the detector "fires"
    on an episode when its switch would have fired (score >= 1 for the switchers). Rates carry
    95 % Wilson intervals, AUROC a bootstrap interval over episodes.
    """

    simulator: str
    task: str
    size: int
    quantile: float | None = Field(description="θ quantile (None: the detector uses none)")
    detector: str = Field(description="what was run, e.g. 'peak-window w=10 n_peaks=8'")
    score: str = Field(description="the per-episode score the ROC ranks by")
    calibrator: str | None = Field(None, description="who made θ (None: no θ)")
    shipped: bool = Field(
        False, description="the run's own switcher with its θ and chosen cell (not a variant)"
    )
    settings: dict[str, Any] = Field(default_factory=dict)
    n_test: int
    n_failed: int
    n_success: int
    auroc: float | None
    auroc_ci: list[float] | None = None
    roc_fpr: list[float] = Field(default_factory=list)
    roc_tpr: list[float] = Field(default_factory=list)
    tpr_at_fpr05: float | None = None
    tpr_at_fpr10: float | None = None
    tpr: float | None = Field(None, description="recall: failed episodes it fired on")
    tpr_ci: list[float] | None = None
    fpr: float | None = Field(None, description="false-alarm rate: successes it fired on")
    fpr_ci: list[float] | None = None
    precision: float | None = None
    accuracy: float | None = Field(None, description="(TP + TN) / test episodes")
    f1: float | None = None
    f1_fire_always: float | None = Field(
        None, description="F1 of a detector that fires on every episode (the class balance)"
    )
    calibration_f1: float | None = Field(
        None, description="the same cell's F1 on the calibration rollouts (chosen there)"
    )
    fire_rate: float = Field(description="episodes it fired on / test episodes")
    lead_time_steps: list[int] = Field(
        default_factory=list, description="event - first firing, per detected failure"
    )
    lead_time_median_s: float | None = None
    lead_time_iqr_s: list[float] | None = None
    pre_emptive_fraction: float | None = Field(
        None, description="detected failures where it fired before the failure event"
    )
    false_alarms_per_min: float | None = Field(
        None, description="firings on successful episodes per minute of successful operation"
    )
    first_fire_steps: list[int] = Field(
        default_factory=list, description="per test episode, the first firing step (-1: never)"
    )
    statement: str | None = Field(None, description="a false-alarm guarantee, where one holds")


class TriggerComparison(QuantileRow):
    """The shield against the random trigger matched to it, on the same seeds (paired)."""

    simulator: str
    task: str
    size: int
    quantile: float
    n_episodes: int
    shield_success: float
    random_success: float
    success_diff: float = Field(description="shield minus random, paired over seeds")
    success_diff_ci: list[float] | None
    shield_violation: float
    random_violation: float
    violation_diff: float
    violation_diff_ci: list[float] | None
    shield_intervention: float
    random_intervention: float
    verdict: Literal["better", "worse", "indistinguishable"] = Field(
        description="by the success difference's 95 % interval: above 0, below 0, or across"
    )


class ReportWarning(StrictModel):
    """One line of the report's summary box."""

    code: str
    ok: bool = Field(description="False: this undermines the result")
    message: str
    where: str = Field("", description="'sim/task M=k θq', or '' for the whole run")


class EvaluationReport(QuantileList):
    """The evaluation sweep of a run (schema in spec/schemas/EvaluationReport.json)."""

    schema_version: Literal[1] = 1
    config_hash: str
    simulators: list[str]
    tasks: list[str]
    sizes: list[int]
    quantiles: list[float | Literal["none"]]
    n_groups: int
    episodes_per_group: int
    rows: list[RowSummary]
    missing_cells: list[str] = Field(
        default_factory=list, description="cells with no result (a worker died); never hidden"
    )
    uncalibrated: list[str] = Field(
        default_factory=list, description="hybrid rows not run: their size has no thresholds"
    )
    complete: bool
    thresholds_source: dict[str, str] = Field(
        default_factory=dict, description="'sim/task/m<k>' -> sha256 of the thresholds used"
    )
    detection: list[DetectorMetrics] = Field(
        default_factory=list, description="detector metrics on the held-out test episodes"
    )
    triggers: list[TriggerComparison] = Field(
        default_factory=list, description="each hybrid row against its matched random trigger"
    )
    warnings: list[ReportWarning] = Field(
        default_factory=list, description="the summary box: what could undermine the result"
    )
    headline: str = Field("", description="whether the shield beats the random trigger")


class ComparisonRow(QuantileRow):
    """One row of the cross-simulator comparison."""

    task: str
    mode: Mode
    size: int | None
    quantile: float | Literal["none"] | None
    by_simulator: dict[str, RowSummary | None]
    success_diff: float | None = Field(None, description="target minus source success rate")
    violation_diff: float | None = None


class ComparisonReport(StrictModel):
    """The same ensemble and thresholds evaluated in several simulators."""

    schema_version: Literal[1] = 1
    source_simulator: str = Field(description="where the thresholds were calibrated")
    simulators: list[str]
    rows: list[ComparisonRow]
    uncalibrated: list[str] = Field(
        default_factory=list, description="hybrid rows not run: no thresholds in the source"
    )
    complete: bool


class StageRecord(StrictModel):
    """One stage of a run in the manifest."""

    name: str
    finished_utc: str
    artifacts: dict[str, str] = Field(default_factory=dict, description="relative path -> sha256")
    wall_s: float = 0.0


class RunManifest(StrictModel):
    """What a run used: versions, the config hash, every artifact's sha256."""

    schema_version: Literal[1] = 1
    created_utc: str
    config_hash: str
    versions: dict[str, str | None]
    command: list[str] = Field(default_factory=list)
    inputs: dict[str, str] = Field(default_factory=dict, description="input path -> sha256")
    stages: dict[str, StageRecord] = Field(default_factory=dict)
