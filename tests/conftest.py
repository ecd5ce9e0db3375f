"""Fixtures that run manami as real processes on loopback (the machinery is services/testing.py), and the
rule behind make check's fast tier: a test that starts a process is marked ``process`` (``browser`` and
``netns`` imply it), and one that is not marked and starts one fails, naming the rule."""

from __future__ import annotations

import multiprocessing.process
import os
import signal
import subprocess
from collections.abc import Callable, Generator, Iterator
from pathlib import Path
from typing import Any

import pytest

from services.testing import TestRobot, TwoHosts

#: the test running now in this process, while it is one that may start no process
_UNMARKED: list[str] = []


def _refusing(start: Callable[..., Any]) -> Callable[..., Any]:
    def guarded(*args: Any, **kwargs: Any) -> Any:
        if _UNMARKED:
            raise RuntimeError(
                f"{_UNMARKED[0]} starts a process: mark it @pytest.mark.process (make check leaves it out)"
            )
        return start(*args, **kwargs)

    return guarded


# a suite started in the background (`cmd &` in a script, nohup) inherits SIGINT ignored, and so would
# every process it starts: Python then installs no KeyboardInterrupt, and the tests' Ctrl-C (SIGINT) to
# manami status --watch or experiment run --pause was lost (they ran on, and failed after 30 s). A handler
# here is reset to the default by exec, so the processes the tests start get SIGINT as a terminal gives it.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

subprocess.Popen.__init__ = _refusing(subprocess.Popen.__init__)  # type: ignore[method-assign]
multiprocessing.process.BaseProcess.start = _refusing(multiprocessing.process.BaseProcess.start)  # type: ignore[method-assign]


@pytest.hookimpl(wrapper=True)
def pytest_xdist_auto_num_workers(config: pytest.Config) -> Generator[None, int, int]:
    """``-n auto``: half as many workers again as cores. A process test waits in real time for much of
    its run (a session's pace, the learner's deadlines, a page frozen on purpose) and uses a third of a
    core meanwhile: with a worker per core the cores stood idle about a third of the suite.
    The tests that start no process (``-m "not process"``: make check) keep a worker per core: they
    never wait, and a third worker only made them slower. PYTEST_XDIST_AUTO_NUM_WORKERS still sets the number."""
    cores = yield
    if os.environ.get("PYTEST_XDIST_AUTO_NUM_WORKERS") or config.option.markexpr == "not process":
        return cores
    return max(cores, cores * 3 // 2)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if item.get_closest_marker("browser") or item.get_closest_marker("netns"):
            item.add_marker(pytest.mark.process)
    # the slow ones first, then the other process tests: handed out one at a time (--maxschedchunk=1),
    # the quick ones then fill in around them instead of a slow one starting last and running alone
    items.sort(key=lambda item: (item.get_closest_marker("slow") is None, item.get_closest_marker("process") is None))


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None) -> Iterator[None]:
    if item.get_closest_marker("process") is None:
        _UNMARKED.append(item.nodeid)
    try:
        return (yield)
    finally:
        _UNMARKED.clear()


#: whether the test's call phase failed (its robot's service logs are then printed)
_CALL_FAILED = pytest.StashKey[bool]()


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Iterator[pytest.TestReport]:
    report: pytest.TestReport = yield
    if report.when == "call":
        item.stash[_CALL_FAILED] = report.failed
    return report


@pytest.fixture
def on_failure(request: pytest.FixtureRequest) -> Iterator[list[Callable[[], str]]]:
    """Texts to print when the test's call fails: append a function that gives one (a body's logs)."""
    reports: list[Callable[[], str]] = []
    yield reports
    if request.node.stash.get(_CALL_FAILED, False):
        for report in reports:
            print(report())


def _stopped(test_robot: TestRobot, request: pytest.FixtureRequest) -> None:
    """End the robot's processes; a failed test's report then shows what its services logged."""
    test_robot.stop_all()
    if request.node.stash.get(_CALL_FAILED, False):
        print(test_robot.log_tails())


@pytest.fixture
def robot(tmp_path: Path, request: pytest.FixtureRequest) -> Iterator[TestRobot]:
    """A robot with its router running; start services with ``robot.start(name)``."""
    test_robot = TestRobot(tmp_path)
    try:
        test_robot.start("router")
        yield test_robot
    finally:
        _stopped(test_robot, request)


@pytest.fixture
def bare_robot(tmp_path: Path, request: pytest.FixtureRequest) -> Iterator[TestRobot]:
    """Like ``robot`` but nothing started (for tests that run ``manami up`` themselves)."""
    test_robot = TestRobot(tmp_path)
    try:
        yield test_robot
    finally:
        _stopped(test_robot, request)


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
