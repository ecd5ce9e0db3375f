"""Fixtures that run manami as real processes on loopback (the machinery is services/testing.py)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from services.testing import TestRobot


@pytest.fixture
def robot(tmp_path: Path) -> Iterator[TestRobot]:
    """A robot with its router running; start services with ``robot.start(name)``."""
    test_robot = TestRobot(tmp_path)
    try:
        test_robot.start("router")
        yield test_robot
    finally:
        test_robot.stop_all()


@pytest.fixture
def bare_robot(tmp_path: Path) -> Iterator[TestRobot]:
    """Like ``robot`` but nothing started (for tests that run ``manami up`` themselves)."""
    test_robot = TestRobot(tmp_path)
    try:
        yield test_robot
    finally:
        test_robot.stop_all()
