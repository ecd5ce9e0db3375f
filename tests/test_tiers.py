"""The fast tier's rule (tests/conftest.py): a test not marked ``process`` cannot start one, so make check,
which leaves the marked ones out, starts none."""

from __future__ import annotations

import multiprocessing
import subprocess
import sys

import pytest


def test_an_unmarked_test_that_starts_a_process_is_refused_naming_the_rule() -> None:
    with pytest.raises(RuntimeError, match=r"test_tiers\.py::.* starts a process: mark it @pytest\.mark\.process"):
        subprocess.run([sys.executable, "-c", "pass"], check=True)
    with pytest.raises(RuntimeError, match="starts a process"):
        multiprocessing.get_context("spawn").Process(target=print).start()


@pytest.mark.process
def test_a_marked_test_starts_one() -> None:
    assert subprocess.run([sys.executable, "-c", "pass"], check=True).returncode == 0


@pytest.mark.browser
def test_browser_implies_process(request: pytest.FixtureRequest) -> None:
    assert request.node.get_closest_marker("process") is not None
