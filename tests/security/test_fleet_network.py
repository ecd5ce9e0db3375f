"""A lab fleet for real: three robots, each in a network namespace of its own, and a lab namespace
with the router and one learner host, all over mutual TLS with the access control ``manami certs
--robots`` generated. Every robot learns; a command forged with robot B's identity for robot A is
refused by the router: A's motion hears exactly its learner's commands, not one of the forgeries.

Needs root and iproute2 (network namespaces); skipped otherwise.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from collections.abc import Iterator
from pathlib import Path

import pytest

from protocol import keys
from protocol.catalogue import load_catalogue
from services.testing import ROOT, Lab, TwoHosts, logged_steps as steps, wait_until
from services.up.processes import ServiceProcess, free_port, service_argv
from tests.bus.test_processes import assert_whole_log

pytestmark = [pytest.mark.slow, pytest.mark.netns]

ROBOTS = ("r1", "r2", "r3")
SERVICES = ("participant", "audio", "range", "vision", "motion", "voice")
STEPS = 5
FORGED = 20
DEADLINES = {f"learner.deadlines.{name}": 3.0 for name in ("actuators", "talk", "distance", "emotion")}


@pytest.fixture
def lab() -> Iterator[Lab]:
    reason = TwoHosts.unavailable()
    if reason:
        pytest.skip(reason)
    network = Lab(len(ROBOTS))
    try:
        network.setup()
    except subprocess.CalledProcessError as exc:
        network.teardown()
        pytest.skip(f"network namespaces are not available here: {exc.stderr.decode().strip()}")
    try:
        yield network
    finally:
        network.teardown()


def test_three_robots_learn_through_one_router_and_none_can_command_another(lab: Lab, tmp_path: Path):
    certs = tmp_path / "certs"
    lab_hosts = [arg for index in range(len(ROBOTS)) for arg in ("--robot", lab.lab_ip(index))]
    made = subprocess.run(
        [
            sys.executable,
            "-m",
            "services.cli",
            "certs",
            "--out",
            str(certs),
            "--robots",
            ",".join(ROBOTS),
            "--learners",
            "lab-host",
            *lab_hosts,
            "--days",
            "2",
        ],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
    )
    assert made.returncode == 0, made.stderr
    port = free_port()
    processes: list[ServiceProcess] = []

    def start(namespace: str, name: str, log: str, overrides: dict) -> ServiceProcess:
        process = ServiceProcess(
            name,
            [*lab.run_in(namespace), *service_argv(name, None, overrides)],
            log_path=tmp_path / "logs" / f"{log}.log",
            cwd=ROOT,
        )
        processes.append(process)
        return process

    try:
        start(
            lab.lab,
            "router",
            "router",
            {
                "bus.listen": [f"tls/0.0.0.0:{port}"],
                "bus.tls.dir": str(certs / "router"),
                "router.access_control": str(certs / "router" / "access-control.json5"),
            },
        )
        wait_until(lambda: "router listening" in processes[0].log_text(), 30, "the lab's router")
        for index, robot in enumerate(ROBOTS):
            for service in SERVICES:
                start(
                    lab.hosts[index],
                    service,
                    f"{robot}-{service}",
                    {
                        "robot": robot,
                        "bus.connect": [f"tls/{lab.lab_ip(index)}:{port}"],
                        "bus.tls.dir": str(certs / "robots" / robot / service),
                    },
                )
        host = start(
            lab.lab,
            "learner",
            "learner-host",
            {
                "robots": list(ROBOTS),
                "bus.connect": [f"tls/127.0.0.1:{port}"],
                "bus.tls.dir": str(certs / "learners" / "lab-host"),
                "learner.data": str(tmp_path / "data"),
                "learner.quiet": True,
                "learner.wait_for": list(SERVICES),
                "learner.startup_timeout": 60.0,
                "learner.step_interval": 0.2,
                **DEADLINES,
            },
        )
        wait_until(
            lambda: all(len(steps(tmp_path / "data" / r)) >= STEPS for r in ROBOTS),
            180,
            f"{STEPS} steps of every robot",
        )
        for robot in ROBOTS:
            records = steps(tmp_path / "data" / robot)
            assert_whole_log(records, len(records))
            assert {r.robot for r in records} == {robot} and not any(r.degraded for r in records)

        # robot r2's identity forges action commands for r1, on r1's command key
        action = load_catalogue().actions[0]
        forged = "hold = 0.0\n" + "".join(
            textwrap.dedent(f"""
            [[message]]
            at = {i * 0.01:.2f}
            key = "{keys.action("r1")}"
            type = "action"
            step = {10**6 + i}
            category = 0
            action = {{ id = "{action.id}", category = "{action.category}", words = "{action.words}", motion = "{action.motion}" }}
            """)
            for i in range(FORGED)
        )
        script = tmp_path / "forged.toml"
        script.write_text(forged)
        sent = subprocess.run(
            [
                *lab.run_in(lab.hosts[1]),
                sys.executable,
                "-m",
                "services.cli",
                "inject",
                str(script),
                "--set",
                "robot=r2",
                "--connect",
                f"tls/{lab.lab_ip(1)}:{port}",
                "--set",
                f"bus.tls.dir={certs / 'robots' / 'r2' / 'web'}",  # the console's: its row puts no action
            ],
            capture_output=True,
            text=True,
            timeout=60,
            cwd=ROOT,
        )
        assert sent.returncode == 0, sent.stderr
        host.stop(timeout=10)  # no more real commands: r1's motion has heard all it will
        logged = len(steps(tmp_path / "data" / "r1"))
        status = subprocess.run(
            [
                *lab.run_in(lab.lab),
                sys.executable,
                "-m",
                "services.cli",
                "status",
                "motion",
                "--json",
                "--set",
                "robot=r1",
                "--connect",
                f"tls/127.0.0.1:{port}",
                "--set",
                f"bus.tls.dir={certs / 'learners' / 'lab-host'}",
            ],
            capture_output=True,
            text=True,
            timeout=60,
            cwd=ROOT,
        )
        assert status.returncode == 0, status.stderr
        motion = json.loads(status.stdout.splitlines()[0])
        heard = motion["received"].get(keys.action("r1"), 0)
        # every command of r1's learner (one a step, and perhaps one of a step it was stopped in), none forged
        assert logged <= heard <= logged + 1 and motion["step"] < 10**6, (motion, logged)
    finally:
        for process in reversed(processes):
            process.stop(timeout=10)
