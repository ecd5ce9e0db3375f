"""The tables of the manual's data page (docs/participants-data.md): its files and its bus topics, read
back so that tests can hold them to what the code writes and puts (tests/test_data_page.py,
tests/experiments/test_private_study.py)."""

from __future__ import annotations

import re
from pathlib import Path

PAGE = Path(__file__).resolve().parents[1] / "docs" / "participants-data.md"


def table(heading: str, text: str | None = None) -> list[list[str]]:
    """The rows (cells, stripped) of the first table after the line ``heading``, its header left out."""
    page = PAGE.read_text() if text is None else text
    section = page[page.index(f"\n{heading}\n") :]
    rows = []
    for line in section.splitlines()[2:]:
        if line.startswith("#"):
            break
        if line.startswith("|") and not set(line) <= set("|- "):
            rows.append([cell.strip() for cell in line.strip().strip("|").split("|")])
    return rows[1:]


def pattern(path: str) -> re.Pattern[str]:
    """A path of the page as a regex: ``<name>`` is one name's part, ``**`` any path below."""
    parts = re.split(r"(<[^>]+>|\*\*)", path)
    text = "".join("[^/]+" if p.startswith("<") else ".+" if p == "**" else re.escape(p) for p in parts)
    return re.compile(f"^{text}$")


def file_patterns() -> list[tuple[str, re.Pattern[str]]]:
    """Every path the Files table names (its first cell's `code`), with its pattern."""
    return [(path, pattern(path)) for row in table("### Files") for path in re.findall(r"`([^`]+)`", row[0])]


def unlisted(paths: list[str]) -> list[str]:
    """The ``paths`` (``<study>/...``) no path of the Files table matches."""
    patterns = [compiled for _, compiled in file_patterns()]
    return [path for path in paths if not any(p.match(path) for p in patterns)]
