"""Every service of the browser body (``manami up --body browser``: ``browser_body``) ends on SIGINT
(a terminal's Ctrl-C reaches the whole group) or SIGTERM (``manami up``'s stop) within 1 s, with
exit code 0. No page is needed: each service starts and waits for one (the learner for the avatar
page, the back-ends for its frames and levels), which is when a stop comes most often.

One process a service (the suite's time is short: a browser body's start is seconds of CPU a
service), the signals taken in turn: every service gets SIGINT and SIGTERM through the same handler
(``stop_on_signals``), so each is shown with one and both signals are shown. The figure is printed
(``-s``)."""

from __future__ import annotations

import signal
import time
from pathlib import Path
from typing import Any

import pytest

from services.config import load_config
from services.testing import TestRobot, loopback_router, wait_until
from services.up.command import browser_body
from services.up.processes import free_port, wait_for_port

pytestmark = pytest.mark.process

TOKEN = "t" * 32
#: the browser body's services, as manami up starts them
SERVICES, BODY = browser_body(list(load_config(environ={}).up.services), TOKEN, "a" * 32)
#: each service with a signal, in turn
STOPS = [(service, (signal.SIGINT, signal.SIGTERM)[i % 2]) for i, service in enumerate(SERVICES)]
#: the bound of a clean stop
STOP_SECONDS = 1.0


def settings(service: str, robot: str, data: Path, endpoint: str) -> dict[str, Any]:
    """``manami up --body browser``'s settings for ``service`` of ``robot`` (``__`` for dots)."""
    fields: dict[str, Any] = {k.replace(".", "__"): v for k, v in BODY.items() if k.split(".")[0] == service}
    if service == "router":
        return {"router__listen": [endpoint]}
    fields |= {"robot": robot, "bus__connect": [endpoint]}
    if service == "learner":
        fields["learner__data"] = str(data / robot)
    if service == "web":
        fields["web__listen"] = f"127.0.0.1:{free_port()}"
    return fields


@pytest.mark.parametrize(("service", "signum"), STOPS, ids=[f"{s}-{signal.Signals(n).name}" for s, n in STOPS])
def test_each_browser_body_service_ends_within_1_s_of_sigint_or_sigterm_with_exit_code_0(
    tmp_path: Path, service: str, signum: int
) -> None:
    robot = TestRobot(tmp_path)
    with loopback_router() as endpoint:
        where = f"tcp/127.0.0.1:{free_port()}" if service == "router" else endpoint  # a router: its own
        try:
            process = robot.start(service, wait=False, **settings(service, robot.id, tmp_path, where))
            if service == "router":
                wait_for_port(where, 20, process)
            else:
                marker = f"{service} up for robot {robot.id}"
                wait_until(lambda: marker in process.log_text() or not process.running(), 30, f"{service} to be up")
                assert process.running(), process.log_text()
            asked = time.monotonic()
            process.signal(signum)
            try:
                code: int | None = process.popen.wait(10)
            except Exception:
                code = None
            took = time.monotonic() - asked
        finally:
            robot.stop_all()
    figure = f"{service}: {signal.Signals(signum).name} {took:.3f} s (exit {code})"
    print(figure)
    assert code == 0 and took < STOP_SECONDS, f"{figure}\n{process.log_text()[-2000:]}"
