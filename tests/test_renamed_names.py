"""Renamed and moved public names keep working under their old name.

`run_episodes`' policies: ``act(obs, state)`` is now ``step(obs, state)`` (`act` is the backup
controller's, ``act(state, obs, mask)``, the other way round); the old name warns
(`DeprecationWarning`). `safechem_core.schemas` was split into `schemas`, `thresholds` and
`schema_base`; every name it had is still importable from it. ``checkpoint_hash`` (never a
bare hash: the estimator's identity key) is now ``estimator_key`` on estimators, thresholds,
calibration reports, rollouts files, the calibrators' third argument and the `calibrate` CLI;
old files load and keep their binding, old code and flags work and warn. The pipeline records'
``threshold`` (a quantile level) is now ``quantile`` and the sweep's ``thresholds``
``quantiles`` (``evaluation.quantiles``, ``--quantiles``): the committed runs made before
load, validate and keep their hashes; the old attributes, flag and ``--set`` path warn.
"""

from __future__ import annotations

import json
import logging
import warnings
from pathlib import Path
from typing import Any

import h5py
import jsonschema
import numpy as np
import pytest

import safechem_core as sc
from safechem_core import schema_base, schemas, thresholds
from safechem_core.calibration import KdeCalibrator
from safechem_core.calibration.rollouts import load_rollout_variances
from safechem_core.cli import build_parser, main
from safechem_core.cli.common import resolve_aliases
from safechem_core.cli.config_flags import config_from_args
from safechem_core.errors import CheckpointError, ConfigError
from safechem_core.interfaces import estimator_key_of
from safechem_core.pipeline.config import (
    CalibrationReport,
    CellResult,
    ComparisonReport,
    EvaluationReport,
    PipelineConfig,
    RowSummary,
    pipeline_hash,
)
from safechem_core.pipeline.rollouts import collect_rollouts, load_rollouts
from safechem_core.pipeline.runner import BackupPolicy, EpisodeResult, StepOut, run_episodes
from safechem_core.schemas import Thresholds
from safechem_core.shield import Shield
from safechem_core.testing import check_calibrator, check_estimator
from safechem_core.testing.doubles import ToyBackup, ToyTaskEnv
from safechem_core.toy.estimator import ToyEstimator

SCHEMAS = Path(__file__).resolve().parents[1] / "spec" / "schemas"

SEEDS = [0, 1, 2, 3]


def _outcomes(results: list[EpisodeResult]) -> list[tuple[Any, ...]]:
    return [(r.seed, r.success, r.violation_kind, r.length, r.switched) for r in results]


class _OldStylePolicy:
    """A policy of a user's own, written against the old protocol (only `act`)."""

    estimator_s = 0.0

    def __init__(self) -> None:
        self.inner = BackupPolicy(ToyBackup())

    def reset(self, n_envs: Any = None, mask: Any = None, seeds: Any = None) -> None:
        self.inner.reset(n_envs=n_envs, mask=mask, seeds=seeds)

    def act(self, obs: np.ndarray, state: Any) -> StepOut:
        return self.inner.step(obs, state)


class _OverridesAct(BackupPolicy):
    """A subclass that overrides the old name: its override is what runs."""

    calls = 0

    def act(self, obs: np.ndarray, state: Any) -> StepOut:
        type(self).calls += 1
        return super().act(obs, state)


def test_step_runs_without_a_warning() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        run_episodes(ToyTaskEnv(n_envs=2, seed=0), BackupPolicy(ToyBackup()), SEEDS)


def test_the_old_act_of_the_in_tree_policies_warns_and_means_step() -> None:
    env = ToyTaskEnv(n_envs=2, seed=0)
    obs, _ = env.reset(seed=0)
    a, b = BackupPolicy(ToyBackup()), BackupPolicy(ToyBackup())
    a.reset(n_envs=2)
    b.reset(n_envs=2)
    with pytest.warns(DeprecationWarning, match=r"BackupPolicy.act\(obs, state\) is deprecated"):
        old = a.act(obs, env.task_state())
    new = b.step(obs, env.task_state())
    np.testing.assert_array_equal(old.action, new.action)


def test_a_policy_with_only_act_still_runs_with_a_warning() -> None:
    clean = run_episodes(ToyTaskEnv(n_envs=2, seed=0), BackupPolicy(ToyBackup()), SEEDS)
    with pytest.warns(DeprecationWarning, match=r"call step\(obs, state\)"):
        old = run_episodes(ToyTaskEnv(n_envs=2, seed=0), _OldStylePolicy(), SEEDS)  # type: ignore[arg-type]
    assert _outcomes(old) == _outcomes(clean)


def test_a_subclass_overriding_act_keeps_its_override() -> None:
    _OverridesAct.calls = 0
    with pytest.warns(DeprecationWarning):
        got = run_episodes(ToyTaskEnv(n_envs=2, seed=0), _OverridesAct(ToyBackup()), SEEDS)
    assert _OverridesAct.calls > 0
    clean = run_episodes(ToyTaskEnv(n_envs=2, seed=0), BackupPolicy(ToyBackup()), SEEDS)
    assert _outcomes(got) == _outcomes(clean)


#: the public names `safechem_core.schemas` defined before the split
SCHEMAS_NAMES = (
    "Kind KINDS StrictModel EmptyConfig SimulatorConfig SwitcherConfig ProgressSwitcherConfig "
    "SwitcherRef CombinedSwitcherConfig CalibratorConfig ConformalCalibratorConfig "
    "FalseAlarmBound THETA_MAX THETA_RANGE_FACTOR EstimatorIdentity Thresholds Registration "
    "FR3_JOINT_ACC_LIMIT_RAD_S2 EnvelopeConfig DEFAULT_BUDGET_S DEFAULT_BACKUP_BUDGET_S "
    "ShieldConfig load_model validate_model format_validation_error"
).split()


def test_schemas_still_has_every_name_it_had() -> None:
    assert sorted(schemas.__all__) == sorted(SCHEMAS_NAMES)
    for name in SCHEMAS_NAMES:
        assert hasattr(schemas, name), name
    for module in (thresholds, schema_base):
        for name in SCHEMAS_NAMES:
            if hasattr(module, name):
                assert getattr(schemas, name) is getattr(module, name), name


# --------------------------------------------------------------------------------------------
# checkpoint_hash -> estimator_key

KEY = "toy-0123456789abcdef+members=3"
#: the deprecation message, whatever holds the old name
RENAMED = r"checkpoint_hash is deprecated: .* now called estimator_key\. Fix: set and read"


def _old_format(record: dict[str, Any]) -> dict[str, Any]:
    """A record as versions before the rename wrote it: the key under its old name, in place."""
    return {("checkpoint_hash" if k == "estimator_key" else k): v for k, v in record.items()}


def _thresholds(key: str | None = KEY) -> Thresholds:
    return Thresholds(
        quantiles=[0.9, 0.95],
        components=list(range(7)),
        theta=[[1e-3] * 7, [2e-3] * 7],
        n_samples=[50] * 7,
        estimator_key=key,
    )


def _shield(estimator: Any, th: Thresholds) -> Shield:
    return Shield(estimator, sc.create("switcher", "peak-window"), ToyBackup(), th)


def test_a_thresholds_file_written_before_the_rename_loads_and_binds(
    tmp_path: Path, host: Any
) -> None:
    old = _old_format(_thresholds().model_dump(mode="json"))
    path = tmp_path / "old.json"
    path.write_text(json.dumps(old, indent=2))
    jsonschema.validate(old, json.loads((SCHEMAS / "Thresholds.json").read_text()))
    th = Thresholds.load(path)
    assert th.estimator_key == KEY and th.bound
    bound = sc.create("estimator", "toy", n_members=3)
    bound.estimator_key = KEY
    _shield(bound, th)  # the binding holds
    other = sc.create("estimator", "toy", n_members=3)
    other.estimator_key = "toy-fedcba9876543210+members=3"
    with pytest.raises(CheckpointError, match="calibrated for checkpoint toy-0123"):
        _shield(other, th)
    with pytest.warns(DeprecationWarning, match=RENAMED):
        assert th.checkpoint_hash == KEY
    th.save(tmp_path / "new.json")  # new files carry the new name only
    new = json.loads((tmp_path / "new.json").read_text())
    assert new["estimator_key"] == KEY and "checkpoint_hash" not in new
    path.write_text(json.dumps({**old, "estimator_key": "another"}))
    with pytest.raises(ConfigError, match="estimator_key 'another' and checkpoint_hash"):
        Thresholds.load(path)


def test_a_calibration_report_written_before_the_rename_still_validates() -> None:
    old = {
        "simulator": "toy", "task": "toy", "size": 3, "rollouts": "rollouts/toy/toy/m3.hdf5",
        "rollouts_sha256": "00" * 32, "checkpoint_hash": KEY, "n_episodes": 4, "n_success": 3,
        "n_failed": 1, "n_violations": 1, "thresholds": "thresholds.json",
        "thresholds_sha256": "11" * 32, "grid_quantile": 0.95, "min_components": 3, "grid": [],
        "chosen_f1": 1.0,
    }  # fmt: skip
    jsonschema.validate(old, json.loads((SCHEMAS / "CalibrationReport.json").read_text()))
    report = CalibrationReport.model_validate(old)
    assert report.estimator_key == KEY
    assert report.model_dump(mode="json") == {
        **{k: v for k, v in old.items() if k != "checkpoint_hash"},
        "estimator_key": KEY,
        **{k: v for k, v in report.model_dump(mode="json").items() if k not in old},
    }


class _SetsTheOldName(ToyEstimator):
    """A third-party estimator written before the rename: it sets `checkpoint_hash`."""

    def __init__(self) -> None:
        super().__init__(n_members=3)
        self.checkpoint_hash = KEY


class _DeclaresTheOldName(ToyEstimator):
    """One that declares the old name as a class attribute (shadowing the alias)."""

    checkpoint_hash = KEY  # type: ignore[assignment]


class _DuckTyped:
    """Not a subclass at all: only the old attribute."""

    checkpoint_hash = KEY


@pytest.mark.parametrize(
    "make",
    [_SetsTheOldName, lambda: _DeclaresTheOldName(n_members=3), _DuckTyped],
    ids=["sets", "declares", "duck-typed"],
)
def test_an_estimator_with_only_the_old_name_is_read_through_the_helper_with_a_warning(
    make: Any,
) -> None:
    with pytest.warns(DeprecationWarning, match=RENAMED):
        assert estimator_key_of(make()) == KEY


@pytest.mark.usefixtures("host")
def test_an_estimator_with_only_the_old_name_still_binds_and_passes_the_kit() -> None:
    for make in (_SetsTheOldName, lambda: _DeclaresTheOldName(n_members=3)):
        with pytest.warns(DeprecationWarning, match=RENAMED):
            est = make()
            _shield(est, _thresholds())
            with pytest.raises(CheckpointError):
                _shield(est, _thresholds("toy-fedcba9876543210+members=3"))
            check_estimator(make)


@pytest.mark.usefixtures("host")
def test_the_core_estimators_keep_the_old_name_as_a_deprecated_alias() -> None:
    est = sc.create("estimator", "toy-risky", n_members=3)
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)  # the new name warns nowhere
        key = estimator_key_of(est)
        _shield(est, _thresholds(key))
        check_estimator(lambda: sc.create("estimator", "toy-risky", n_members=3))
    assert key is not None and key.endswith("+members=3")
    with pytest.warns(DeprecationWarning, match=r"RiskyToyEstimator\.checkpoint_hash is dep"):
        assert est.checkpoint_hash == key
    with pytest.warns(DeprecationWarning, match=RENAMED):
        est.checkpoint_hash = "set-through-the-old-name"
    assert est.estimator_key == "set-through-the-old-name"


class _OldCalibrator(KdeCalibrator):
    """A calibrator written before the rename: its third parameter is `checkpoint_hash`."""

    def calibrate(  # type: ignore[override]
        self, samples: Any, quantiles: Any = (0.9, 0.95, 0.99), checkpoint_hash: Any = None, *,
        components: Any = None, episodes: Any = None,
    ) -> Thresholds:  # fmt: skip
        return super().calibrate(samples, quantiles, checkpoint_hash, components=components)


def test_the_calibrators_take_the_key_positionally_and_the_old_keyword_warns() -> None:
    check_calibrator(_OldCalibrator)  # the kit (and the pipeline) pass it positionally
    samples = np.random.default_rng(0).gamma(2.0, 1e-4, (300, 7))
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        assert KdeCalibrator().calibrate(samples, (0.9,), KEY).estimator_key == KEY
    for name in ("kde", "conformal"):
        cal = sc.create("calibrator", name)
        eps = [samples[i : i + 10] for i in range(0, 300, 10)]
        with pytest.warns(DeprecationWarning, match=r"calibrate\(checkpoint_hash=\.\.\.\) is"):
            rec = cal.calibrate(samples, (0.9,), checkpoint_hash=KEY, episodes=eps)
        assert rec.estimator_key == KEY
        with pytest.raises(ConfigError, match="disagree"), pytest.warns(DeprecationWarning):
            cal.calibrate(samples, (0.9,), "another", checkpoint_hash=KEY, episodes=eps)


@pytest.mark.usefixtures("host")
def test_a_rollouts_file_written_before_the_rename_keeps_its_binding(tmp_path: Path) -> None:
    cfg = PipelineConfig(rollouts={"n_episodes": 12, "n_envs": 4, "seed": 5})
    path = collect_rollouts(cfg, "toy", "toy", 3, tmp_path / "ro.hdf5")
    with h5py.File(path, "a") as fh:  # as versions before the rename wrote it
        key = str(fh.attrs["estimator_key"])
        del fh.attrs["estimator_key"]
        fh.attrs["checkpoint_hash"] = key
    assert key.endswith("+members=3")
    ro = load_rollouts(path)
    assert ro.estimator_key == key and load_rollout_variances(path).estimator_key == key
    with pytest.warns(DeprecationWarning, match=RENAMED):
        assert ro.checkpoint_hash == key
    out = tmp_path / "th.json"
    assert main(["calibrate", str(path), "--out", str(out), "--components", "0,1,2"]) == 0
    assert Thresholds.load(out).estimator_key == key  # the thresholds keep the binding
    npz = tmp_path / "old.npz"  # a user's .npz with the old key name
    sigma2 = np.random.default_rng(1).gamma(2.0, 1e-4, (4, 30, 8))
    np.savez(npz, sigma2=sigma2, success=np.ones(4, bool), checkpoint_hash=np.array("feedbeef"))
    assert load_rollout_variances(npz).estimator_key == "feedbeef"


def test_calibrate_checkpoint_hash_still_works_hidden_and_warns(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = tmp_path / "ro.npz"
    sigma2 = np.random.default_rng(2).gamma(2.0, 1e-4, (6, 30, 8))
    np.savez(src, sigma2=sigma2, success=np.ones(6, bool))
    out = tmp_path / "th.json"
    assert main(["calibrate", str(src), "--out", str(out), "--checkpoint-hash", "abc"]) == 0
    assert Thresholds.load(out).estimator_key == "abc"
    err = capsys.readouterr().err
    (line,) = [x for x in err.splitlines() if "deprecated" in x]
    assert "--checkpoint-hash is deprecated; use --estimator-key" in line
    sub = build_parser()._subparsers._group_actions[0].choices["calibrate"]  # type: ignore[union-attr]
    shown = sub.format_help()
    assert "--estimator-key" in shown and "--checkpoint-hash" not in shown
    argv = ["calibrate", str(src), "--out", str(tmp_path / "x.json"), "--estimator-key", "abc"]
    assert main([*argv, "--checkpoint-hash", "other"]) == 2  # the two spellings disagree


# --------------------------------------------------------------------------------------------
# threshold -> quantile (the pipeline records), thresholds -> quantiles (the sweep's list)

#: a committed run made before the rename (config.json, cells/, report.json, manifest.json)
OLD_RUN = Path(__file__).resolve().parents[1] / "docs" / "results" / "cpu_recipe_9k"
ROW_RENAMED = r"\.threshold is deprecated: it is now called quantile"


def _old_json(path: Path, key: str) -> Any:
    """A committed file, checked to hold `key`, a name from before the rename."""
    text = path.read_text(encoding="utf-8")
    assert f'"{key}":' in text
    return json.loads(text)


def test_the_committed_runs_written_before_the_rename_load_and_validate() -> None:
    run = OLD_RUN / "pick_place_pipeline"
    cfg = schemas.load_model(PipelineConfig, run / "config.json")
    assert cfg.evaluation.quantiles == ["none", 0.95]
    report = schemas.load_model(EvaluationReport, run / "report.json")
    assert report.quantiles == ["none", 0.95]
    assert {r.quantile for r in report.rows} == {"none", 0.95, None}
    assert {m.quantile for m in report.detection} >= {0.95, None}
    assert [t.quantile for t in report.triggers] == [0.95]
    cells = sorted((run / "cells").glob("*.json"))
    assert len(cells) == 15
    for path in cells:
        cell = schemas.load_model(CellResult, path)
        assert cell.quantile == (0.95 if cell.mode in ("hybrid", "random") else _none(cell.mode))
    comparison = OLD_RUN.parent / "cpu_run" / "compare" / "comparison.json"
    for name, path, key in (
        ("PipelineConfig", run / "config.json", "thresholds"),
        ("EvaluationReport", run / "report.json", "thresholds"),
        ("CellResult", cells[0], "threshold"),
        ("ComparisonReport", comparison, "threshold"),
    ):
        schema = json.loads((SCHEMAS / f"{name}.json").read_text())
        jsonschema.validate(_old_json(path, key), schema)
    assert schemas.load_model(ComparisonReport, comparison).rows[0].quantile == "none"


def _none(mode: str) -> str | None:
    return "none" if mode == "ensemble" else None


@pytest.mark.parametrize(
    "run", ["pick_place_pipeline", "lift_pipeline", "insertion_pipeline", "pybullet_lift_pipeline"]
)
def test_a_committed_run_keeps_the_config_hash_its_manifest_recorded(run: str) -> None:
    """The manifest and the plan key a run by the config's hash: computed from the old
    spelling, a run made before the rename is still current."""
    cfg = schemas.load_model(PipelineConfig, OLD_RUN / run / "config.json")
    manifest = json.loads((OLD_RUN / run / "manifest.json").read_text(encoding="utf-8"))
    assert pipeline_hash(cfg) == manifest["config_hash"]


def test_the_old_names_read_the_new_ones_with_a_deprecation_warning() -> None:
    report = schemas.load_model(EvaluationReport, OLD_RUN / "pick_place_pipeline" / "report.json")
    comparison = schemas.load_model(
        ComparisonReport, OLD_RUN.parent / "cpu_run" / "compare" / "comparison.json"
    )
    records = [report.rows[0], report.detection[0], report.triggers[0], comparison.rows[0]]
    for record in records:
        with pytest.warns(DeprecationWarning, match=type(record).__name__ + ROW_RENAMED):
            assert record.threshold == record.quantile
    for listing in (report, PipelineConfig().evaluation):
        with pytest.warns(DeprecationWarning, match=r"\.thresholds is deprecated: .* quantiles"):
            assert listing.thresholds == listing.quantiles
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the new names, and loading old files, do not warn
        assert report.rows[0].quantile == "none"
        row = RowSummary.model_validate(report.rows[0].model_dump(mode="json"))
    assert "threshold" not in row.model_dump() and row.quantile == "none"


def test_both_spellings_that_disagree_are_an_error() -> None:
    with pytest.raises(ConfigError, match=r"quantiles .* and thresholds .* disagree"):
        schemas.validate_model(
            PipelineConfig, {"evaluation": {"thresholds": ["none"], "quantiles": [0.9]}}
        )
    same = {"evaluation": {"thresholds": ["none", 0.9], "quantiles": ["none", 0.9]}}
    assert schemas.validate_model(PipelineConfig, same).evaluation.quantiles == ["none", 0.9]


@pytest.mark.parametrize("command", ["demo", "rollouts", "evaluate", "compare"])
def test_the_old_quantiles_flag_still_works_hidden_and_warns(
    command: str, caplog: pytest.LogCaptureFixture
) -> None:
    argv = {"demo": [], "rollouts": ["--out", "r"], "evaluate": ["r"], "compare": ["r"]}[command]
    argv = [*argv, "--source", "mujoco", "--sims", "pybullet"] if command == "compare" else argv
    args = build_parser().parse_args([command, *argv, "--thresholds", "none,0.9"])
    with caplog.at_level(logging.WARNING, logger="safechem"):
        resolve_aliases(args)
    assert args.sweep_quantiles == "none,0.9"
    (record,) = [r for r in caplog.records if "deprecated" in r.getMessage()]
    assert record.getMessage().startswith("--thresholds is deprecated; use --quantiles")
    sub = build_parser()._subparsers._group_actions[0].choices[command]  # type: ignore[union-attr]
    shown = sub.format_help()
    assert "--quantiles" in shown and "--thresholds" not in shown


def test_the_old_config_key_and_set_path_still_set_the_quantiles(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    old = tmp_path / "old.json"
    old.write_text(json.dumps({"evaluation": {"sizes": [4], "thresholds": ["none", 0.9]}}))
    args = build_parser().parse_args(["rollouts", "--out", "r", "--config", str(old)])
    assert config_from_args(args).evaluation.quantiles == ["none", 0.9]
    args.sweep_quantiles = "none,0.99"  # a flag overrides the file's value under its old name
    assert config_from_args(args).evaluation.quantiles == ["none", 0.99]
    args = build_parser().parse_args(
        ["rollouts", "--out", "r", "--set", 'evaluation.thresholds=["none", 0.99]']
    )
    with caplog.at_level(logging.WARNING, logger="safechem"):
        cfg = config_from_args(args, PipelineConfig())  # over a config that has the new key
    assert cfg.evaluation.quantiles == ["none", 0.99]
    (record,) = [r for r in caplog.records if "deprecated" in r.getMessage()]
    assert "--set evaluation.thresholds is deprecated; use --set evaluation.quantiles" in (
        record.getMessage()
    )
