"""The CLI on bad input: non-zero exit, one paragraph naming the file, field and fix, no traceback.

The commands run in this process (tests/cli/cli_helpers.py): an exception escaping `main` fails
the test, and what it printed is searched for a traceback. Refusals by a real process (its exit
status, no traceback on its stderr): tests/cli/test_doors.py.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import pytest

pytest.importorskip("torch")

from tests.cli.cli_helpers import CliRun, cli_in
from tests.ensemble.ensemble_helpers import random_checkpoint

pytestmark = pytest.mark.slow  # each test runs CLI commands on an ensemble checkpoint


def assert_clean_error(proc: CliRun, *needles: str) -> None:
    assert proc.returncode != 0, proc.stdout
    assert "Traceback" not in proc.stderr and "Traceback" not in proc.stdout, proc.stderr
    for needle in needles:
        assert needle in proc.stderr, proc.stderr
    assert "Fix" in proc.stderr or "fix" in proc.stderr, proc.stderr


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("cli")
    random_checkpoint(n_members=3)[0].save(root / "ens.pt")
    return root


@pytest.fixture
def cli(
    workdir: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> Callable[..., CliRun]:
    """`cli(*args)`: the command run in this process, in `workdir`."""
    return cli_in(workdir, capsys, monkeypatch)


def rollouts_args(run: str, checkpoint: Path) -> list[str]:
    return [
        "rollouts",
        "--out",
        run,
        "--sims",
        "toy",
        "--tasks",
        "toy",
        "--estimator",
        "bc-rnn-ensemble",
        "--estimator-config",
        json.dumps({"checkpoint": str(checkpoint)}),
        "--rollout-episodes",
        "2",
        "--sizes",
        "3",
        "--workers",
        "0",
        "--no-progress",
    ]


def test_corrupted_checkpoint(workdir: Path, cli: Callable[..., CliRun]) -> None:
    bad = workdir / "bad.pt"
    bad.write_bytes((workdir / "ens.pt").read_bytes()[:3000])  # truncated
    proc = cli(*rollouts_args("run_bad", bad))
    assert_clean_error(proc, "bad.pt", "CheckpointError", "truncated, corrupted")


def test_mismatched_thresholds(workdir: Path, cli: Callable[..., CliRun]) -> None:
    from safechem_core.pipeline.run_dir import RunDir
    from safechem_core.schemas import Thresholds

    proc = cli(*rollouts_args("run_mm", workdir / "ens.pt"))
    assert proc.returncode == 0, proc.stderr
    # thresholds that name another checkpoint, where the run expects this one's
    Thresholds(
        quantiles=[0.9, 0.95, 0.99],
        components=list(range(7)),
        theta=[[1.0] * 7] * 3,
        bandwidths=[0.1] * 7,
        n_samples=[10] * 7,
        estimator_key="00" * 32,
        window=10,
        n_peaks=8,
    ).save(RunDir(workdir / "run_mm").thresholds("toy", "toy", 3))
    proc = cli(
        "evaluate",
        "run_mm",
        "--sizes",
        "3",
        "--groups",
        "1",
        "--episodes",
        "2",
        "--workers",
        "0",
        "--no-progress",
    )
    assert proc.returncode != 0
    out = proc.stdout + proc.stderr
    assert "Traceback" not in out
    assert "CheckpointError: thresholds were calibrated for checkpoint 0000" in out
    assert "Fix: recalibrate" in out


def test_malformed_config(workdir: Path, cli: Callable[..., CliRun]) -> None:
    (workdir / "cfg.json").write_text(json.dumps({"simulators": ["toy"], "taks": ["toy"]}))
    proc = cli("evaluate", "run_mm", "--config", "cfg.json", "--no-progress")
    assert_clean_error(proc, "cfg.json", "field 'taks'", "remove it or use one of")
    (workdir / "cfg2.json").write_text('{"simulators": ["toy"')
    proc = cli("evaluate", "run_mm", "--config", "cfg2.json", "--no-progress")
    assert_clean_error(proc, "cfg2.json", "not valid JSON")
    proc = cli("evaluate", "run_mm", "--config", "missing.json", "--no-progress")
    assert_clean_error(proc, "missing.json", "cannot read the file")


def test_not_a_dataset(workdir: Path, cli: Callable[..., CliRun]) -> None:
    proc = cli("train", "--dataset", "ens.pt", "--out", "x.pt")
    assert_clean_error(proc, "ens.pt", "not a readable HDF5 file")


def test_unknown_demo_preset_is_refused_before_any_work(
    workdir: Path, cli: Callable[..., CliRun]
) -> None:
    proc = cli("demo", "--preset", "laptop", "--out", "run_preset", "--no-progress")
    assert_clean_error(proc, "unknown preset 'laptop'", "cpu")
    assert not (workdir / "run_preset" / "demos").exists()  # refused before the demos stage


def test_unknown_demo_precision_is_refused_before_any_work(
    workdir: Path, cli: Callable[..., CliRun]
) -> None:
    proc = cli("demo", "--precision", "half", "--out", "run_half", "--no-progress")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "--precision: invalid choice: 'half'" in proc.stderr and "'bfloat16'" in proc.stderr
    assert not (workdir / "run_half").exists()


def test_demo_sizes_follow_the_preset() -> None:
    from safechem_core.pipeline.demo import DemoSizes

    assert DemoSizes().n_members() == 5  # quick
    assert DemoSizes(preset="cpu").n_members() == 5
    assert DemoSizes(preset="cpu", members=10).train_overrides() == {"n_members": 10}
    assert DemoSizes().n_demos() == 450  # quick
    assert DemoSizes(preset="cpu").n_demos() == 900  # 450 lifted 86 of 100 held out, 900 95
    assert DemoSizes(preset="cpu", demos=12).n_demos() == 12
