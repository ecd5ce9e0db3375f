"""Every service of the browser body (``manami up --body browser``: ``browser_body``) ends on SIGINT
(a terminal's Ctrl-C reaches the whole group) and on SIGTERM (``manami up``'s stop) within 1 s, with
exit code 0. No page is needed: each service starts and waits for one (the learner for the avatar
page, the back-ends for its frames and levels), which is when a stop comes most often.

Two processes of the service at once, for two robots (a router: two routers), as ``manami up`` stops
its services at once: one gets SIGINT, the other SIGTERM. The figures are printed (``-s``)."""

from __future__ import annotations

import signal
import time
from pathlib import Path
from typing import Any

import pytest

from services.common.config import load_config
from services.testing import TestRobot, loopback_router, wait_until
from services.up.command import browser_body
from services.up.processes import ServiceProcess, free_port, wait_for_port

pytestmark = pytest.mark.process

TOKEN = "t" * 32
#: the browser body's services, as manami up starts them
SERVICES, BODY = browser_body(list(load_config(environ={}).up.services), TOKEN)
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


@pytest.mark.parametrize("service", SERVICES)
def test_each_browser_body_service_ends_within_1_s_of_sigint_or_sigterm_with_exit_code_0(
    tmp_path: Path, service: str
) -> None:
    robot = TestRobot(tmp_path)
    ids = [f"{robot.id}a", f"{robot.id}b"]
    with loopback_router() as endpoint:
        # a router's own endpoint each; every other service joins the test's router
        endpoints = [f"tcp/127.0.0.1:{free_port()}" for _ in ids] if service == "router" else [endpoint] * 2
        processes: list[ServiceProcess] = []
        try:
            for robot_id, where in zip(ids, endpoints):
                fields = settings(service, robot_id, tmp_path, where)
                processes.append(robot.start(service, wait=False, log_name=f"{service}-{robot_id}", **fields))
            for process, robot_id, where in zip(processes, ids, endpoints):
                if service == "router":
                    wait_for_port(where, 20, process)
                else:
                    marker = f"{service} up for robot {robot_id}"
                    wait_until(
                        lambda p=process, m=marker: m in p.log_text() or not p.running(), 30, f"{service} to be up"
                    )
                    assert process.running(), process.log_text()
            asked = time.monotonic()
            for process, signum in zip(processes, (signal.SIGINT, signal.SIGTERM)):
                process.signal(signum)
            took: dict[str, float] = {}
            codes: dict[str, int | None] = {}
            for process, signum in zip(processes, (signal.SIGINT, signal.SIGTERM)):
                name = signal.Signals(signum).name
                try:
                    codes[name] = process.popen.wait(max(0.0, asked + 10 - time.monotonic()))
                except Exception:
                    codes[name] = None
                took[name] = round(time.monotonic() - asked, 3)
        finally:
            robot.stop_all()
    figures = ", ".join(f"{name} {seconds:.3f} s (exit {codes[name]})" for name, seconds in took.items())
    print(f"{service}: {figures}")
    logs = "\n".join(p.log_text()[-2000:] for p in processes)
    assert codes == {"SIGINT": 0, "SIGTERM": 0}, f"{service}: {figures}\n{logs}"
    assert max(took.values()) < STOP_SECONDS, f"{service}: {figures}\n{logs}"
