"""Fixtures that run manami as real processes on loopback (the machinery is services/testing.py)."""

from __future__ import annotations

import os
import shutil
import subprocess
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


class TwoHosts:
    """Two network namespaces joined by a veth pair: ``robot`` at ``robot_ip``, ``pc`` at ``pc_ip``."""

    def __init__(self, tag: str) -> None:
        self.robot, self.pc = f"mn{tag}r", f"mn{tag}p"
        self.robot_ip, self.pc_ip = "10.231.7.1", "10.231.7.2"
        self._veth = (f"mv{tag}r", f"mv{tag}p")

    def setup(self) -> None:
        left, right = self._veth
        for command in (
            ["netns", "add", self.robot], ["netns", "add", self.pc],
            ["link", "add", left, "type", "veth", "peer", "name", right],
            ["link", "set", left, "netns", self.robot], ["link", "set", right, "netns", self.pc],
            ["-n", self.robot, "addr", "add", f"{self.robot_ip}/24", "dev", left],
            ["-n", self.pc, "addr", "add", f"{self.pc_ip}/24", "dev", right],
            ["-n", self.robot, "link", "set", left, "up"], ["-n", self.pc, "link", "set", right, "up"],
            ["-n", self.robot, "link", "set", "lo", "up"], ["-n", self.pc, "link", "set", "lo", "up"],
        ):
            subprocess.run(["ip", *command], check=True, capture_output=True, timeout=10)

    def teardown(self) -> None:
        for namespace in (self.robot, self.pc):  # deleting a namespace deletes its end of the veth pair
            subprocess.run(["ip", "netns", "delete", namespace], capture_output=True, timeout=10)

    def run_in(self, namespace: str) -> list[str]:
        return ["ip", "netns", "exec", namespace]


@pytest.fixture
def two_hosts() -> Iterator[TwoHosts]:
    """A robot and a PC as two network namespaces (needs root and iproute2; skipped otherwise)."""
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("two-host tests need root and the ip command (network namespaces)")
    hosts = TwoHosts(str(os.getpid() % 100000))
    try:
        hosts.setup()
    except subprocess.CalledProcessError as exc:
        hosts.teardown()
        pytest.skip(f"network namespaces are not available here: {exc.stderr.decode().strip()}")
    try:
        yield hosts
    finally:
        hosts.teardown()
