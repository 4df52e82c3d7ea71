"""docs/own_policy.md (the README section "Shield your own policy") stays runnable."""

from __future__ import annotations

from pathlib import Path

DOC = Path(__file__).resolve().parents[2] / "docs" / "own_policy.md"


def test_the_code_block_runs(capsys) -> None:  # type: ignore[no-untyped-def]
    text = DOC.read_text()
    assert text.startswith("## Shield your own policy")
    block = text.split("```python\n")[1].split("```")[0]
    exec(compile(block, str(DOC), "exec"), {})
    out = capsys.readouterr().out
    assert "learned" in out or "backup" in out
