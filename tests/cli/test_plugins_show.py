"""`plugins show KIND NAME` prints a component's config fields with types, defaults, docs."""

from __future__ import annotations

import json

import pytest

from safechem_core.cli import main


@pytest.mark.usefixtures("host")
def test_show_prints_every_field_with_its_default_and_description(capsys) -> None:
    assert main(["plugins", "show", "switcher", "peak-window", "--json"]) == 0
    rows = {r["field"]: r for r in json.loads(capsys.readouterr().out)}
    assert {"window", "n_peaks", "min_components", "latch", "burn_in"} <= set(rows)
    assert rows["window"]["default"] == 10 and rows["window"]["type"] == "int"
    assert "window holds w + 1 steps" in rows["window"]["description"]
    assert main(["plugins", "show", "calibrator", "conformal"]) == 0
    text = capsys.readouterr().out
    assert "fit_fraction" in text and "= 0.5" in text


@pytest.mark.usefixtures("host")
def test_show_names_what_is_missing(capsys) -> None:
    assert main(["plugins", "show", "switcher"]) == 2
    assert "KIND and NAME" in capsys.readouterr().err
    assert main(["plugins", "show", "switcher", "nope"]) == 2
    assert "known switchers" in capsys.readouterr().err
