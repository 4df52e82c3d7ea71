"""`safechem-shield select`: one simulator and task, clear errors, nothing written on error."""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("torch")

from safechem_core.cli import main
from tests.ensemble.ensemble_helpers import random_checkpoint


@pytest.fixture
def checkpoint(tmp_path: Path) -> Path:
    ckpt, _ = random_checkpoint(n_members=2, hidden=4)
    path = tmp_path / "e.pt"
    ckpt.save(path)
    return path


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--tasks", "lift,insertion"], "select scores on one simulator and one task"),
        (["--tasks", "lift", "--sims", "mujoco,pybullet"], "--sims 'mujoco,pybullet'"),
        (["--tasks", "lift", "--episodes", "0"], "episodes=0"),
        (["--tasks", "lift", "--n-envs", "0"], "n_envs=0"),
        (["--tasks", "lift", "--seed", "-1"], "seed=-1"),
    ],
)
def test_bad_input_is_one_clear_error(
    checkpoint: Path,
    tmp_path: Path,
    extra: list[str],
    message: str,
    capsys: pytest.CaptureFixture[str],
) -> None:
    out = tmp_path / "best.pt"
    rc = main(["select", str(checkpoint), *extra, "--out", str(out)])
    assert rc == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not out.exists()


def test_a_missing_candidate_or_an_out_over_one_is_refused(
    checkpoint: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    missing = tmp_path / "nope.pt"
    assert main(["select", str(checkpoint), str(missing), "--tasks", "lift",
                 "--out", str(tmp_path / "b.pt")]) == 2  # fmt: skip
    assert "nope.pt" in capsys.readouterr().err
    assert main(["select", str(checkpoint), "--tasks", "lift", "--out", str(checkpoint)]) == 2
    assert "e.pt" in capsys.readouterr().err


def test_demo_refuses_selection_on_the_toy_chain(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = tmp_path / "run"
    rc = main(["demo", "--sims", "toy", "--select-episodes", "4", "--out", str(run)])
    assert rc == 2
    err = capsys.readouterr().err
    assert "--select-episodes 4 with --sims toy" in err and "Traceback" not in err
    assert not (run / "config.json").exists()
