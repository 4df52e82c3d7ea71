"""The README stays true: its example plugin is the tested one, its commands are what CI runs."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def test_example_plugin_files_appear_verbatim() -> None:
    for rel in ("pyproject.toml", "safechem_hold/plugin.py", "tests/test_conformance.py"):
        text = (ROOT / "examples" / "safechem-hold" / rel).read_text()
        assert text in README, f"README's copy of examples/safechem-hold/{rel} is stale"


def test_quickstart_has_exactly_two_commands_and_ci_uses_the_test_one() -> None:
    assert README.count("<!-- main-command -->") == 1
    assert README.count("<!-- test-command -->") == 1
    ci = (ROOT / ".ci" / "run").read_text()
    assert "<!-- test-command -->" in ci and 'eval "$test_cmd"' in ci
    test_cmd = README.split("<!-- test-command -->")[1].split("\n")[2]
    assert "pytest" in test_cmd and "constraints.txt" in test_cmd
    main_cmd = README.split("<!-- main-command -->")[1].split("\n")[2]
    assert main_cmd.endswith("safechem-shield demo")


def test_api_example_runs(capsys) -> None:  # type: ignore[no-untyped-def]
    block = README.split("Using the API")[1].split("```python\n")[1].split("```")[0]
    exec(compile(block, "README.md", "exec"), {})  # the README's own example, verbatim
    out = capsys.readouterr().out
    assert "learned" in out or "backup" in out
