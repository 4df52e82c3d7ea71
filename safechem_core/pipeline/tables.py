"""Markdown and CSV tables from rows of values (numbers formatted once, here)."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from typing import Any


def fmt(value: Any) -> str:
    """A cell's text: floats to 3 decimals, None/NaN as '--'."""
    if value is None:
        return "--"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return "--" if math.isnan(value) else f"{value:.3f}"
    return str(value)


def markdown_table(
    head: Sequence[str], rows: Sequence[Sequence[Any]], bold_row: int | None = None
) -> str:
    """A GitHub Markdown table; `bold_row` (index) is set in bold."""
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for i, row in enumerate(rows):
        cells = [fmt(v) for v in row]
        if i == bold_row:
            cells = [f"**{c}**" for c in cells]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def csv_table(head: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """CSV text (empty cell for None)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(head)
    for row in rows:
        w.writerow(["" if v is None else repr(v) if isinstance(v, float) else v for v in row])
    return buf.getvalue()
