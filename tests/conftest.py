"""Fixtures that run manami as real processes on loopback (the machinery is services/testing.py)."""

from __future__ import annotations

import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest

from services.testing import TestRobot, TwoHosts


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


@pytest.fixture
def two_hosts() -> Iterator[TwoHosts]:
    """A robot and a PC as two network namespaces (needs root and iproute2; skipped otherwise)."""
    reason = TwoHosts.unavailable()
    if reason:
        pytest.skip(reason)
    hosts = TwoHosts()
    try:
        hosts.setup()
    except subprocess.CalledProcessError as exc:
        hosts.teardown()
        pytest.skip(f"network namespaces are not available here: {exc.stderr.decode().strip()}")
    try:
        yield hosts
    finally:
        hosts.teardown()
