"""The terminal blocks of the manual's experiments page (docs/experiments.md) are what the commands print:
docs/experiments/make_docs.py runs them again here and every block must match (timings aside). No picture of
text stands in for them."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("make_docs", ROOT / "docs" / "experiments" / "make_docs.py")
make_docs = importlib.util.module_from_spec(spec)
spec.loader.exec_module(make_docs)


@pytest.mark.process
@pytest.mark.timeout(240)  # runs every experiment command the page shows: 15-65 s on 2 loaded cores
def test_the_pages_command_outputs_are_what_the_commands_print(tmp_path: Path) -> None:
    written = make_docs.page_blocks(make_docs.PAGE.read_text())
    fresh = make_docs.transcripts(tmp_path)
    assert sorted(written) == sorted(fresh)
    for name, text in fresh.items():
        assert make_docs.masked(written[name]) == make_docs.masked(text), name


def test_no_picture_of_a_terminal_is_left() -> None:
    # the page's pictures are relative to docs/, where it lives
    pictures = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", make_docs.PAGE.read_text())
    assert len(pictures) >= 6 and all(picture.startswith("experiments/") for picture in pictures)
    assert all((make_docs.PAGE.parent / picture).exists() for picture in pictures)
    for stem in ("experiment-run", "experiment-status", "analyze-paper", "analyze-study", "virtual-table"):
        assert not (ROOT / "docs" / "experiments" / f"{stem}.png").exists()
