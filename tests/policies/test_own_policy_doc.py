"""The README section "Shield your own policy" stays runnable."""

from __future__ import annotations

from pathlib import Path

README = Path(__file__).resolve().parents[2] / "README.md"


def test_the_code_block_runs(capsys) -> None:  # type: ignore[no-untyped-def]
    section = README.read_text().split("## Shield your own policy")[1].split("\n## ")[0]
    block = section.split("```python\n")[1].split("```")[0]
    exec(compile(block, "README.md", "exec"), {})
    out = capsys.readouterr().out
    assert "learned" in out or "backup" in out
