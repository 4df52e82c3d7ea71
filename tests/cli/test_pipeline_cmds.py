"""The pipeline commands end to end on the toy components (demo, calibrate --grid, evaluate,
compare, report)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from safechem_core.cli import main
from tests.cli.cli_helpers import DEMO_FLAGS


@pytest.mark.slow
def test_demo_toy_then_each_command(toy_demo: tuple[Path, str], capsys) -> None:
    run, out = toy_demo  # `demo --sims toy DEMO_FLAGS` (tests/cli/conftest.py), then copied
    assert "success rate %" in out and "safety violations %" in out
    for rel in (
        "config.json",
        "manifest.json",
        "rollouts/toy/toy/m5.hdf5",
        "calibration/toy/toy/m5/thresholds.json",
        "calibration/toy/toy/m5/grid.md",
        "calibration/toy/toy/m5/density.png",
        "evaluation/report.json",
        "evaluation/tables/success.csv",
        "evaluation/tables/violations.md",
        "evaluation/figures/sweep__toy__toy.png",
        "report.html",
    ):
        assert (run / rel).is_file(), rel
    man = json.loads((run / "manifest.json").read_text())
    assert set(man["stages"]) == {"rollouts", "calibrate", "evaluate"}
    assert man["versions"]["numpy"] and man["stages"]["calibrate"]["artifacts"]
    page = (run / "report.html").read_text()
    assert page.count("data:image/png;base64,") >= 3
    assert not re.search(r"(src|href)=\"https?://", page)  # reads offline
    assert "<table>" in page and "window=" in page

    report = (run / "evaluation" / "report.json").read_bytes()
    # the same command again resumes: nothing changes
    assert main(["evaluate", str(run), "--no-progress"]) == 0
    assert (run / "evaluation" / "report.json").read_bytes() == report
    assert main(["calibrate", str(run), "--grid"]) == 0
    assert "| window | n_peaks |" in capsys.readouterr().out
    assert main(["compare", str(run), "--source", "toy", "--sims", "toy"]) == 0
    assert (run / "compare" / "comparison.md").is_file()
    assert main(["report", str(run)]) == 0
    assert "Cross-simulator comparison" in (run / "report.html").read_text()


@pytest.mark.slow
@pytest.mark.usefixtures("host")
def test_demo_twice_with_the_same_seeds_gives_identical_reports(
    toy_demo_once: tuple[Path, str], tmp_path: Path
) -> None:
    first, _ = toy_demo_once  # the first run: `demo --sims toy DEMO_FLAGS`, earlier
    again = tmp_path / "again"
    assert main(["demo", "--sims", "toy", "--out", str(again), *DEMO_FLAGS]) == 0
    for rel in (
        "evaluation/report.json",
        "evaluation/tables/success.md",
        "calibration/toy/toy/m5/thresholds.json",
        "calibration/toy/toy/m5/grid.csv",
    ):
        assert (first / rel).read_bytes() == (again / rel).read_bytes(), rel


def test_not_a_run_directory_is_a_clear_error(tmp_path, capsys) -> None:
    assert main(["report", str(tmp_path)]) == 2
    assert "not a run directory" in capsys.readouterr().err
