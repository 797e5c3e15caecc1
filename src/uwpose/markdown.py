"""Markdown pieces shared by the reports (results, turbidity study, sweep summary)."""

from __future__ import annotations

import os
from pathlib import Path

NOT_RUN = "not run"  # the cell of a run that has no (readable) evaluation


def table(header: list[str], rows: list[list[str]]) -> list[str]:
    """Lines of a Markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return lines + ["| " + " | ".join(row) + " |" for row in rows]


def relative_link(target: Path, out: Path) -> str:
    """``target`` as a link from the Markdown file ``out`` (relative to its folder)."""
    return Path(os.path.relpath(Path(target).resolve(), Path(out).resolve().parent)).as_posix()
