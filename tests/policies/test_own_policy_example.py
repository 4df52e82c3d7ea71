"""The own-policy example runs end to end on a tiny configuration (toy simulator, no physics)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

pytest.importorskip("torch")

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "own-policy" / "own_policy.py"


def _load() -> object:
    spec = importlib.util.spec_from_file_location("own_policy_example", EXAMPLE)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


TINY = ["--demos", "12", "--epochs", "40", "--calibration", "4", "--episodes", "4", "--n-envs", "4"]


@pytest.mark.slow
@pytest.mark.parametrize("wrap", ["ensemble", "sampled"])
def test_example_prints_the_table(wrap: str, capsys: pytest.CaptureFixture[str]) -> None:
    rows = _load().main([*TINY, "--wrap", wrap, "--members", "2", "--samples", "2"])  # type: ignore[attr-defined]
    assert [r["run"] for r in rows] == ["policy alone", "policy + shield"]
    for r in rows:
        for key in ("success", "violations", "intervention"):
            assert 0.0 <= r[key] <= 1.0
    out = capsys.readouterr().out
    assert "success" in out and "violations" in out and "intervention" in out


def test_the_readme_command_is_the_script() -> None:
    readme = (EXAMPLE.parent / "README.md").read_text()
    assert "examples/own-policy/own_policy.py" in readme
