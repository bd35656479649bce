"""How the reports write numbers and tables (markdown)."""
from __future__ import annotations

import math


def pct(v) -> str:
    """A share as a percentage with one decimal; ``-`` for None."""
    return "-" if v is None else f"{100 * v:.1f}%"


def num(v, digits: int = 3) -> str:
    """A number with ``digits`` significant digits; ``-`` for None, NaN and infinity."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v:.{digits}g}"


def table(head: list[str], rows: list[list[str]]) -> list[str]:
    """Lines of a markdown table."""
    return ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + ["| " + " | ".join(r) + " |" for r in rows]
