"""Fault injection on the CLI's inputs and outputs (docs/results/fault_injection_io.md): every
bad input ends in one clear paragraph (field, value, fix), a non-zero exit, no traceback, and
nothing destroyed. The commands run in this process (tests/cli/cli_helpers.py), except where
the test is about another process: the run directory's lock, and the bound on reaching Ray."""

from __future__ import annotations

import json
import os
import socket
import stat
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import h5py
import numpy as np
import pytest

pytest.importorskip("torch")

from safechem_core.cli import main
from safechem_core.datasets import Episode, write_robomimic
from safechem_core.pipeline.run_dir import RunDir
from tests.cli.cli_helpers import CliRun, cli_in
from tests.ensemble.ensemble_helpers import random_checkpoint

TINY = ["--set", "hidden_dim=8", "--set", "n_modes=2", "--set", "steps_per_epoch=2"]
TINY += ["--set", "batch_size=4", "--set", "seq_length=4", "--no-progress"]

pytestmark = pytest.mark.slow  # toy rollouts (a module fixture), then commands on them


def subprocess_cli(*args: str, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    """The command as its own process (for the tests about another process)."""
    return subprocess.run(
        [sys.executable, "-m", "safechem_core.cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=dict(os.environ),
        timeout=timeout,
    )


def refused(proc: CliRun | subprocess.CompletedProcess[str], *needles: str, code: int = 2) -> None:
    assert proc.returncode == code, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout, proc.stderr
    for needle in needles:
        assert needle in proc.stderr, proc.stderr
    assert "Fix" in proc.stderr, proc.stderr


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """ens.pt (3 members), demos.hdf5 (8 finite demos) and run/ (rollouts of ens.pt)."""
    root = tmp_path_factory.mktemp("io")
    random_checkpoint(n_members=3)[0].save(root / "ens.pt")
    rng = np.random.default_rng(0)
    eps = [
        Episode(f"demo_{i}", rng.normal(size=(6, 29)), rng.normal(size=(6, 8))) for i in range(8)
    ]
    write_robomimic(root / "demos.hdf5", eps, {"simulator": "synthetic"})
    with pytest.MonkeyPatch.context() as monkeypatch:
        monkeypatch.chdir(root)
        assert main(rollouts_args("run", root / "ens.pt")) == 0
        # the toy-risky estimator succeeds in some episodes: rollouts that can be calibrated
        toy = ["rollouts", "--out", "run_toy", "--rollout-episodes", "40", "--sizes", "3"]
        assert main([*toy, "--workers", "0", "--no-progress"]) == 0
    return root


@pytest.fixture
def cli(
    work: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> Callable[..., CliRun]:
    """`cli(*args)`: the command run in this process, in `work`."""
    return cli_in(work, capsys, monkeypatch)


TOY_RO = Path("run_toy") / "rollouts" / "toy" / "toy" / "m3.hdf5"


def rollouts_args(run: str, checkpoint: Path, *extra: str) -> list[str]:
    return [
        "rollouts", "--out", run, "--sims", "toy", "--tasks", "toy",
        "--estimator", "bc-rnn-ensemble",
        "--estimator-config", json.dumps({"checkpoint": str(checkpoint)}),
        "--rollout-episodes", "6", "--sizes", "3", "--workers", "0", "--no-progress", *extra,
    ]  # fmt: skip


def poisoned(work: Path, name: str, key: str, value: float) -> Path:
    path = work / name
    path.write_bytes((work / "demos.hdf5").read_bytes())
    with h5py.File(path, "a") as fh:
        ds = fh[f"data/demo_3/{key}"]
        arr = ds[()]
        arr[2, 1] = value
        ds[...] = arr
    return path


# ---------------------------------------------------------------------- thresholds bound


def test_rollouts_bind_the_ensemble_identity_on_the_root(work: Path) -> None:
    with h5py.File(work / "run" / "rollouts" / "toy" / "toy" / "m3.hdf5", "r") as fh:
        ident = json.loads(fh.attrs["estimator_identity"])
        assert fh.attrs["estimator_key"] == ident["content_hash"]  # all 3 members: no suffix
        assert ident["members"] == ident["n_members_total"] == 3
        assert "estimator_key" not in fh["data"].attrs


def test_standalone_calibrate_binds_the_pipeline_rollouts(
    work: Path, cli: Callable[..., CliRun]
) -> None:
    proc = cli("calibrate", str(TOY_RO), "--out", "th.json")
    assert proc.returncode == 0, proc.stderr
    th = json.loads((work / "th.json").read_text())
    assert th["estimator_key"] and th["estimator_key"].startswith("toy-risky-")  # was null
    assert len(th["sample_range"]) == len(th["components"])
    # a file that records the structured identity (as the ensemble's do) passes it on
    ro = work / "ident.hdf5"
    ro.write_bytes((work / TOY_RO).read_bytes())
    ident = {"content_hash": "ab" * 32, "members": 2, "n_members_total": 5,
             "hidden_reset": 16, "seq_length": 16, "features": "raw"}  # fmt: skip
    with h5py.File(ro, "a") as fh:
        fh.attrs["estimator_identity"] = json.dumps(ident)
        fh.attrs["estimator_key"] = "ab" * 32 + "+members=2"
    proc = cli("calibrate", str(ro), "--out", "th_ident.json")
    assert proc.returncode == 0, proc.stderr
    th = json.loads((work / "th_ident.json").read_text())
    assert th["estimator"]["members"] == 2 and th["estimator_key"].endswith("+members=2")


def test_calibrate_never_overwrites_its_input(work: Path, cli: Callable[..., CliRun]) -> None:
    ro = work / TOY_RO
    before = ro.read_bytes()
    refused(cli("calibrate", str(ro), "--out", str(ro)), "is the input file")
    assert ro.read_bytes() == before


# ---------------------------------------------------------------------- outputs


def test_calibrate_out_device_is_refused_and_the_device_kept(
    work: Path, tmp_path: Path, cli: Callable[..., CliRun]
) -> None:
    node = tmp_path / "null"  # a private /dev/null (major 1, minor 3); never the real one
    try:
        os.mknod(node, stat.S_IFCHR | 0o666, os.makedev(1, 3))
    except PermissionError:
        os.mkfifo(node)
    ino = node.lstat().st_ino
    ro = work / TOY_RO
    refused(cli("calibrate", str(ro), "--out", str(node)), "only ever replace regular")
    assert node.lstat().st_ino == ino and not stat.S_ISREG(node.lstat().st_mode)


def test_demo_out_filesystem_root_is_refused(
    work: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    # in process, with every writer of a run disarmed: a regression must not write into /
    def forbidden(*_a: object, **_k: object) -> None:
        raise AssertionError("a run was about to be written into /")

    monkeypatch.setattr(RunDir, "write_config", forbidden)
    monkeypatch.setattr("safechem_core.pipeline.demo.run_demo", forbidden)
    assert main(["demo", "--sim", "toy", "--out", "/", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "is the filesystem root" in err and "Fix" in err


def test_train_out_equal_to_dataset_is_refused(work: Path, cli: Callable[..., CliRun]) -> None:
    ds = work / "copy.hdf5"
    ds.write_bytes((work / "demos.hdf5").read_bytes())
    before = ds.read_bytes()
    refused(cli("train", "--dataset", str(ds), "--out", str(ds), *TINY), "input file")
    assert ds.read_bytes() == before


def test_train_into_unwritable_directory_fails_before_training(
    work: Path, tmp_path: Path, cli: Callable[..., CliRun]
) -> None:
    if os.geteuid() == 0:
        out = Path("/proc/ens.pt")  # root ignores modes; /proc refuses new files to anyone
    else:
        (tmp_path / "ro").mkdir(mode=0o555)
        out = tmp_path / "ro" / "ens.pt"
    t0 = time.monotonic()
    proc = cli("train", "--dataset", "demos.hdf5", "--out", str(out), *TINY)
    refused(proc, "not writable", "nothing was computed")
    assert "train nll" not in proc.stdout and time.monotonic() - t0 < 60


@pytest.mark.parametrize(
    ("key", "value", "needle"),
    [("actions", float("nan"), "actions[2, 1] = nan"), ("obs/joint_pos", np.inf, "obs[2, ")],
)
def test_train_on_non_finite_data_fails_clearly(
    work: Path, cli: Callable[..., CliRun], key: str, value: float, needle: str
) -> None:
    ds = poisoned(work, f"bad_{key.replace('/', '_')}.hdf5", key, value)
    out = work / f"bad_{key.replace('/', '_')}.pt"
    refused(cli("train", "--dataset", str(ds), "--out", str(out), *TINY), needle)
    assert not out.exists()


def test_artifacts_honour_the_umask(work: Path, cli: Callable[..., CliRun]) -> None:
    ro = work / TOY_RO
    old = os.umask(0o022)
    try:
        proc = cli("calibrate", str(ro), "--out", "umask.json")
    finally:
        os.umask(old)
    assert proc.returncode == 0, proc.stderr
    assert stat.S_IMODE((work / "umask.json").stat().st_mode) == 0o644
    assert stat.S_IMODE(ro.stat().st_mode) == 0o666 & ~_umask()


def _umask() -> int:
    old = os.umask(0)
    os.umask(old)
    return old


# ---------------------------------------------------------------------- run directories


def test_symlinked_evaluation_outside_the_run_is_refused(
    work: Path, tmp_path: Path, cli: Callable[..., CliRun]
) -> None:
    run = work / "run_link"
    run.mkdir()
    (run / "config.json").write_text((work / "run" / "config.json").read_text())
    (run / "evaluation").symlink_to(tmp_path)
    proc = cli("evaluate", str(run), "--no-progress")
    refused(proc, "evaluation is a symlink", "outside the run directory")
    assert list(tmp_path.iterdir()) == []


def test_two_runs_into_one_directory_do_not_interleave(work: Path) -> None:
    with RunDir(work / "run").session():  # held by this process; the command is another
        proc = subprocess_cli(*rollouts_args("run", work / "ens.pt"), cwd=work)
    refused(proc, "is in use by another safechem-shield process", f"pid {os.getpid()}")


def test_stale_temporaries_are_removed_on_start(work: Path, cli: Callable[..., CliRun]) -> None:
    stale = work / "run" / "rollouts" / "toy" / "toy" / f".m3.hdf5.{2**22 + 9}.0123456789ab.tmp"
    stale.write_bytes(b"left by kill -9")
    proc = cli(*rollouts_args("run", work / "ens.pt"))
    assert proc.returncode == 0, proc.stderr
    assert not stale.exists()


# ---------------------------------------------------------------------- bounds and timeouts


def test_demo_count_above_the_bound_is_refused(work: Path, cli: Callable[..., CliRun]) -> None:
    proc = cli("demos", "--sims", "toy", "--tasks", "toy", "--demos", "1000000000", "--out",
               "d.hdf5")  # fmt: skip
    refused(proc, "--demos 1000000000 exceeds the bound 20000")


def test_rollout_count_above_the_bound_is_refused(work: Path, cli: Callable[..., CliRun]) -> None:
    proc = cli(*rollouts_args("run_big", work / "ens.pt", "--rollout-episodes", "1000000"))
    refused(proc, "rollouts.n_episodes = 1000000 exceeds the bound 10000")
    assert not (work / "run_big").exists()  # refused before the run directory was made


def test_unreachable_ray_address_fails_in_bounded_time(work: Path) -> None:
    pytest.importorskip("ray")
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    sock.close()  # nothing listens there now: connection refused
    t0 = time.monotonic()  # its own process: Ray's client state stays out of this one
    proc = subprocess_cli(
        *rollouts_args("run_ray", work / "ens.pt", "--executor", "ray", "--address",
                       f"127.0.0.1:{port}"),
        cwd=work,
        timeout=120,
    )  # fmt: skip
    refused(proc, f"cannot reach the Ray cluster at 127.0.0.1:{port}")
    assert time.monotonic() - t0 < 90


def test_demo_demos_above_the_bound_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["demo", "--demos", "100000", "--out", str(tmp_path / "r"), "--no-progress"]) == 2
    assert "--demos 100000 exceeds the bound 20000" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_demo_demos_below_one_is_refused_before_the_run_directory(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["demo", "--demos", "-3", "--out", str(tmp_path / "r"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "--demos -3" in err and "Fix: --demos 1 or more" in err
    assert not (tmp_path / "r").exists()
