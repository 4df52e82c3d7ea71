"""A clone is complete on its own: no tracked file cites a document outside the repository.

Design notes and fact sheets that lived beside the project while it was built are not part of
a clone; what the code relies on is in docs/ and spec/, and figures cite their public source
(Franka's datasheet, franka_description, the paper). This test is the one file that may spell
the forbidden names.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
THIS = Path(__file__).resolve().relative_to(ROOT).as_posix()

#: documents outside the repository: a design note, the shared folder, its fact sheets
OUTSIDE = re.compile(
    rb"DESIGN\.md"
    rb"|(?:\.\./)+shared\b"
    rb"|(?<![\w.-])shared/(?:facts|DESIGN|CONVENTIONS|hooks)"
    rb"|\bfacts/FP3\.md"
)


def tracked_files() -> list[str]:
    try:
        out = subprocess.run(
            ["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout: the tracked files are unknown")
    return [p for p in out.decode().split("\0") if p]


def outside_references(name: str, data: bytes) -> list[str]:
    """`"path:line: text"` for every line of `data` that cites a document outside the repo."""
    hits = []
    for number, line in enumerate(data.splitlines(), start=1):
        if OUTSIDE.search(line):
            text = line.decode("utf-8", "replace").strip()
            hits.append(f"{name}:{number}: {text[:120]}")
    return hits


def test_no_tracked_file_cites_a_document_outside_the_repository() -> None:
    hits = []
    for name in tracked_files():
        path = ROOT / name
        if name == THIS or not path.is_file():
            continue
        hits += outside_references(name, path.read_bytes())
    assert not hits, (
        "these lines cite files that a clone does not have. Fix: cite the document in docs/ or "
        "spec/ that says it (write it there if none does), or the public source (Franka's "
        "FR3 / FP3 datasheet, franka_description, the paper):\n  " + "\n  ".join(hits)
    )


@pytest.mark.parametrize(
    "line",
    [
        b"(DESIGN.md section 4)",
        b"via shared/facts/FP3.md",
        b"see ../shared/CONVENTIONS.md",
        b"coupled (facts/FP3.md, 'Gripper')",
    ],
)
def test_an_outside_reference_is_found(line: bytes) -> None:
    assert outside_references("f", b"ok\n" + line) == [f"f:2: {line.decode()}"]


@pytest.mark.parametrize(
    "line",
    [
        b"docs/architecture.md, 'Two engines, one robot'",
        b"HMAC-SHA256 under a shared key file",
        b"the shared/ folder of a run is its own",
        b"safechem_core/shared_memory.py",
    ],
)
def test_an_ordinary_line_passes(line: bytes) -> None:
    assert outside_references("f", line) == []
