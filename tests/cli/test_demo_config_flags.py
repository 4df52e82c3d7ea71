"""`demo` takes --config (YAML), --set, --switcher, and never replaces a config silently."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from safechem_core.cli import main

SMALL = ["--rollout-episodes", "30", "--groups", "1", "--episodes", "6", "--n-envs", "6",
         "--quantiles", "none,0.9", "--no-progress"]  # fmt: skip

pytestmark = pytest.mark.slow  # the demo (three times), a calibration grid


@pytest.mark.usefixtures("host")
def test_demo_takes_a_yaml_config_set_overrides_and_a_switcher(tmp_path, capsys) -> None:
    cfg = tmp_path / "run.yaml"
    cfg.write_text("grid:\n  windows: [10]\n  n_peaks: [2, 4]\n", encoding="utf-8")
    run = tmp_path / "run"
    argv = ["demo", "--sims", "toy", "--out", str(run), *SMALL, "--config", str(cfg),
            "--switcher-config", '{"burn_in": 2}',
            "--set", "evaluation.backup_only=false"]  # fmt: skip
    assert main(argv) == 0
    written = json.loads((run / "config.json").read_text())
    assert written["grid"]["n_peaks"] == [2, 4]
    assert written["switcher"] == {"name": "peak-window", "config": {"burn_in": 2}}
    assert written["evaluation"]["backup_only"] is False
    capsys.readouterr()
    # the same command again: the config is the same, nothing to say
    assert main(argv) == 0
    assert "differs from this run's settings" not in capsys.readouterr().out
    # another setting: the old config is kept beside, and the user is told
    assert main([*argv, "--set", "evaluation.n_traces=0"]) == 0
    out = capsys.readouterr().out
    assert "differs from this run's settings" in out and "config.previous.json" in out
    previous = json.loads((run / "config.previous.json").read_text())
    assert previous == written


def test_calibrate_grid_takes_the_config_flags_and_says_when_the_config_changes(
    toy_demo: tuple[Path, str], capsys
) -> None:
    run, _ = toy_demo  # a toy demo's run (tests/cli/conftest.py), this test's copy
    capsys.readouterr()
    assert main(["calibrate", str(run), "--grid", "--set", "grid.n_peaks=[2, 3]"]) == 0
    out = capsys.readouterr().out
    assert "config.previous.json" in out
    cal = json.loads((run / "calibration" / "toy" / "toy" / "m5" / "calibration.json").read_text())
    assert sorted({c["settings"]["n_peaks"] for c in cal["grid"]}) == [2, 3]
    # a grid flag without --grid is refused, not ignored
    assert main(["calibrate", str(run), "--switcher", "progress"]) == 2
    assert "add --grid" in capsys.readouterr().err
