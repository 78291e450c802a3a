"""The Markdown of the report pages that check the synthetic worlds (reports/cameras.md, reports/drives.md):
their tables and the closing line that points at the page's figure."""
from __future__ import annotations

from typing import Iterable, Sequence


def row(cells: Iterable[str]) -> str:
    """One table line: `| a | b |`."""
    return "| " + " | ".join(cells) + " |"


def table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> list[str]:
    """A Markdown table's lines: the header, the rule (one `---` per column), one line per row of cells."""
    return [row(header), "|" + "---|" * len(header), *(row(cells) for cells in rows)]


def page(lines: list[str], figure_note: str, figure: str) -> str:
    """The page of `lines`, closed by a line that points at its figure: `<figure_note>: `figures/<figure>`.`"""
    return "\n".join([*lines, "", f"{figure_note}: `figures/{figure}`.", ""])
