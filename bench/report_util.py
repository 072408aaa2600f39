"""Markdown formatting shared by :mod:`bench.report` and :mod:`bench.report_targets`."""

from __future__ import annotations

import math


def f(v, digits=3):
    """A number for a table: 3 significant digits, ∞, or – for missing."""
    if v is None:
        return "–"
    if isinstance(v, float):
        if math.isinf(v):
            return "∞"
        return f"{v:.{digits}g}" if abs(v) < 1000 else f"{v:.0f}"
    return str(v)


def _cell(v) -> str:
    return f(v).replace("|", "\\|")  # a bare | inside a cell (|Δ|) would split it


def md_table(rows: list[list], header: list[str]) -> str:
    lines = ["| " + " | ".join(_cell(h) for h in header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)
