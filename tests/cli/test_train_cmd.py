"""`safechem-shield train`: flags, config file, obs-keys mapping, outputs and clear errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")

from safechem_core.cli import main
from safechem_core.datasets import Episode, write_robomimic
from safechem_core.ensemble.checkpoint import load_checkpoint

TINY = [
    # in this process: the quick preset now trains on two spawned workers, whose start (torch
    # imported in each) cost more than these trainings (tests/ensemble does the same)
    "--set",
    "strategy=sequential",
    "--set",
    "hidden_dim=8",
    "--set",
    "n_modes=2",
    "--set",
    "steps_per_epoch=2",
    "--set",
    "batch_size=4",
    "--set",
    "seq_length=4",
    "--no-progress",
]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    rng = np.random.default_rng(0)
    eps = [
        Episode(f"demo_{i}", rng.normal(size=(6, 29)), rng.normal(size=(6, 8))) for i in range(8)
    ]
    path = tmp_path_factory.mktemp("cli") / "demos.hdf5"
    write_robomimic(
        path,
        eps,
        {"simulator": "synthetic"},
        masks={"train": [f"demo_{i}" for i in range(6)], "valid": ["demo_6", "demo_7"]},
    )
    return path


@pytest.mark.slow
def test_train_writes_checkpoint_and_logs(
    dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "ens.pt"
    rc = main(
        [
            "train",
            "--dataset",
            str(dataset),
            "--preset",
            "quick",
            "--members",
            "2",
            "--epochs",
            "2",
            "--out",
            str(out),
            *TINY,
        ]
    )
    assert rc == 0
    printed = capsys.readouterr().out
    ckpt, digest = load_checkpoint(out)
    assert digest in printed and "valid nll" in printed
    assert ckpt.n_members == 2 and ckpt.config.epochs == 2 and ckpt.config.hidden_dim == 8
    logs = tmp_path / "ens.logs"
    assert sorted(p.name for p in logs.iterdir()) == [
        "member_00.csv",
        "member_01.csv",
        "summary.json",
    ]
    lines = (logs / "member_01.csv").read_text().splitlines()
    assert lines[0] == "epoch,steps,train_nll,valid_nll,elapsed_s" and len(lines) == 3


@pytest.mark.slow
def test_config_file_and_obs_keys(dataset: Path, tmp_path: Path) -> None:
    cfg = tmp_path / "cfg.json"
    cfg.write_text(
        json.dumps(
            {
                "hidden_dim": 8,
                "n_modes": 2,
                "subset_fraction": 0.5,
                "steps_per_epoch": 1,
                "batch_size": 2,
                "seq_length": 3,
                "action_frame": "absolute",  # obs_keys below give 7-D observations
                "strategy": "sequential",  # in this process (the quick preset spawns two)
            }
        )
    )
    keys = tmp_path / "keys.json"
    keys.write_text(json.dumps({"tcp_pose": ["tcp_pose[0:7]"]}))
    out = tmp_path / "c.pt"
    rc = main(
        [
            "train",
            "--dataset",
            str(dataset),
            "--config",
            str(cfg),
            "--members",
            "1",
            "--epochs",
            "1",
            "--obs-keys",
            f"@{keys}",
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    assert rc == 0
    ckpt, _ = load_checkpoint(out)
    assert ckpt.config.subset_fraction == 0.5
    assert ckpt.config.obs_keys == {"tcp_pose": ["tcp_pose[0:7]"]}
    assert len(ckpt.meta["member_demos"][0]) == 3  # half of the 6 train demos


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--set", "hiden_dim=8"], "hiden_dim"),
        (["--set", "nonsense"], "KEY=VALUE"),
        (["--obs-keys", "{tcp_pose: 1}"], "--obs-keys: not valid JSON"),
        (["--obs-keys", '{"tcp_pose": ["eef"]}'], "available keys"),
        (["--members", "0"], "n_members"),
    ],
)
def test_errors_are_one_paragraph(
    dataset: Path,
    tmp_path: Path,
    extra: list[str],
    message: str,
    capsys: pytest.CaptureFixture[str],
) -> None:
    rc = main(
        [
            "train",
            "--dataset",
            str(dataset),
            "--out",
            str(tmp_path / "x.pt"),
            *extra,
            "--no-progress",
        ]
    )
    assert rc == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "x.pt").exists()
