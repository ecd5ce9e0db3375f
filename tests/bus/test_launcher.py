"""The launcher keeps a session alive and stops it quickly: restarts with backoff (the policy
computed by hand), kill -9 of every service in one paced session, signals to one service, to
``manami up`` and to its whole process group, in both participant modes."""

from __future__ import annotations

import json
import os
import signal
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from protocol.catalogue import load_catalogue
from services.config import load_config
from services.learner.algorithms import make_learner
from services.learner.persistence import load_learner
from services.learner.replay import replay
from services.testing import ROOT, BusRobots, TestRobot, wait_until
from protocol.services import UP_SERVICES
from services.up.launcher import RestartPolicy
from services.up.processes import ServiceProcess

SERVICES = UP_SERVICES  # what manami up starts: router, sensors, actuators, the participant, the learner
#: the person answering in real time, in talks of one 3 s window: the paced paths, without 12 s talks
PACED = ("--paced", "--set", "participant.person.max_talk_windows=1")


def test_restart_policy_doubles_from_a_quarter_second_and_gives_up_on_the_fifth_death_in_a_minute() -> None:
    policy = RestartPolicy()
    assert [policy.died("range", t) for t in (0.0, 1.0, 2.0, 3.0)] == [0.25, 0.5, 1.0, 2.0]
    assert policy.died("range", 59.0) is None  # the fifth within 60 s
    assert policy.died("audio", 59.0) == 0.25  # counted per service


def test_restart_policy_forgets_deaths_older_than_its_window_and_waits_at_most_five_seconds() -> None:
    policy = RestartPolicy(deaths=10)
    assert [policy.died("vision", float(t)) for t in range(7)] == [0.25, 0.5, 1.0, 2.0, 4.0, 5.0, 5.0]
    policy = RestartPolicy()
    for t in (0.0, 1.0, 2.0, 3.0):
        policy.died("motion", t)
    # the deaths at 0 and 1 s are more than 60 s ago: this is the third in the window, 0.25 * 2 * 2
    assert policy.died("motion", 61.5) == 1.0


def children(launcher: ServiceProcess) -> dict[str, int]:
    """The launcher's service processes by name (``... services.cli run NAME ...``), by their pids."""
    found = {}
    for pid in Path(f"/proc/{launcher.pid}/task/{launcher.pid}/children").read_text().split():
        try:
            argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        except OSError:  # ended meanwhile
            continue
        if b"run" in argv:
            found[argv[argv.index(b"run") + 1].decode()] = int(pid)
    return found


def alive(pid: int) -> bool:
    """True while ``pid`` runs (a zombie, ended but not yet reaped by its parent, has ended)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:  # gone (ProcessLookupError when it is reaped while being read)
        return False


def ended_within(pids: list[int], seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while any(alive(pid) for pid in pids):
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.01)
    return True


def assert_replays(robot: TestRobot, steps: int | None = None) -> None:
    """The step log is whole and replays, through a fresh learner, to exactly the saved state."""
    records = robot.steps()
    assert [r.step for r in records] == list(range(1, (steps or len(records)) + 1))
    config = load_config(robot.config)
    fresh = make_learner("frac", catalogue=load_catalogue(), params=config.learner.params, seed=config.learner.seed)
    again = replay(records, fresh)
    saved = load_learner(robot.data / "learner-frac.json")
    assert again.step == saved.step == records[-1].step
    np.testing.assert_array_equal(again.q, saved.q)


def starts(robot: TestRobot, name: str) -> int:
    """How many times service ``name`` got ready (its log says so each time)."""
    ready = "router listening on" if name == "router" else f"{name} up for robot"
    log = robot.data / "logs" / f"{name}.log"
    return log.read_text(errors="replace").count(ready) if log.exists() else 0


def summary(robot: TestRobot) -> dict:
    return json.loads((robot.data / "session-summary.json").read_text())


#: a service whose main never looks at its stop event: SIGTERM sets it, and nothing ends
IGNORES_ITS_STOP = """
import sys, threading
from services.config import Config
from services.common.service import run_main

def waits_for_nothing_it_will_get(config, stop):
    print("waiting", file=sys.stderr, flush=True)
    threading.Event().wait()

run_main("hung", waits_for_nothing_it_will_get, Config())
"""


@pytest.mark.process
def test_a_service_that_ignores_sigterm_has_its_threads_stacks_in_its_log_before_it_is_killed(tmp_path: Path) -> None:
    log = tmp_path / "hung.log"
    process = ServiceProcess("hung", [sys.executable, "-c", IGNORES_ITS_STOP], log_path=log)
    wait_until(lambda: "waiting" in process.log_text(), 30, "the service to wait")
    assert process.stop(timeout=0.5) == -signal.SIGKILL
    text = log.read_text()
    # faulthandler's dump: the main thread where it hung, and the stop-on-signals thread that did set the event
    assert "(most recent call first):" in text, text
    assert "line 8 in waits_for_nothing_it_will_get" in text, text
    assert "in watch" in text, text


@pytest.mark.slow
@pytest.mark.process
@pytest.mark.timeout(300)  # eight kills, each waited out to its restart and a whole step: 90 s on 2 loaded cores
def test_kill_9_of_each_service_in_turn_costs_steps_not_the_session(bare_robot: TestRobot) -> None:
    steps = 16
    up = bare_robot.spawn(
        "up", *PACED, "--steps", str(steps), "--listen", bare_robot.endpoint, name="up", read_stdout=False
    )
    killed = []
    for name in SERVICES:
        done = len(bare_robot.steps())
        wait_until(
            lambda done=done, name=name: len(bare_robot.steps()) > done and name in children(up),
            60,
            f"a step before killing {name}",
        )
        pid = children(up)[name]
        os.kill(pid, signal.SIGKILL)
        killed.append(pid)
        wait_until(
            lambda name=name, pid=pid: children(up).get(name) not in (None, pid), 30, f"{name} to be started again"
        )
    wait_until(lambda: not up.running(), 120, "the session to reach its step count")
    assert up.popen.returncode == 0, up.log_text()
    assert_replays(bare_robot, steps)
    assert summary(bare_robot)["restarts"] == {name: 1 for name in SERVICES}
    log = up.log_text()
    for name in SERVICES:
        assert f"{name} ended with exit code -9; starting it again in 0.25 s" in log, log


@pytest.mark.slow
@pytest.mark.process
def test_a_service_dying_five_times_within_a_minute_is_given_up_on_and_the_rest_stop(bare_robot: TestRobot) -> None:
    up = bare_robot.spawn("up", "--steps", "0", "--listen", bare_robot.endpoint, name="up", read_stdout=False)
    for death in range(5):
        wait_until(
            lambda death=death: starts(bare_robot, "range") > death and "range" in children(up),
            30,
            f"range to be up before death {death + 1}",
        )
        pid = children(up)["range"]
        os.kill(pid, signal.SIGKILL)
        wait_until(lambda pid=pid: children(up).get("range") != pid, 30, "range to be reaped")
    wait_until(lambda: not up.running(), 30, "manami up to give up")
    assert up.popen.returncode == 1
    log = up.log_text()
    assert "range ended with exit code -9, 5 times within 60 s: giving up on it and stopping" in log, log
    tail = (bare_robot.data / "logs" / "range.log").read_text().splitlines()[-5:]
    assert tail and all(f"    {line}" in log for line in tail), log  # the end of range's log is shown
    assert summary(bare_robot)["outcome"] == "gave up" and summary(bare_robot)["restarts"]["range"] == 4
    assert_replays(bare_robot)


MODES = {"paced": PACED, "fast": ()}
#: the waits a stop must cut short last a minute, and the launcher would SIGKILL only after 30 s: a
#: stop that waited for either shows as a failure, while a loaded machine's slow exit does not
#: (how long a stop takes is bench/stop.py's figure, not a test's)
LONG_WAITS = (
    "--set",
    "learner.deadlines.talk=60",
    "--set",
    "learner.deadlines.emotion=60",
    "--set",
    "up.stop_timeout=30",
)
STOPPED_WITHIN = 20.0


@pytest.mark.slow
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("service", SERVICES)
@pytest.mark.process
def test_sigterm_to_one_service_ends_it_at_once_with_exit_code_0(
    bare_robot: TestRobot, mode: str, service: str
) -> None:
    """Another service is started again; the learner, stopped, ends the session (its data saved)."""
    up = bare_robot.spawn(
        "up", *MODES[mode], "--steps", "0", "--listen", bare_robot.endpoint, *LONG_WAITS, name="up", read_stdout=False
    )
    wait_until(lambda: len(bare_robot.steps()) >= 2, 60, "two steps")
    pid = children(up)[service]
    os.kill(pid, signal.SIGTERM)
    assert ended_within([pid], STOPPED_WITHIN), f"{service} still runs {STOPPED_WITHIN:g} s after SIGTERM"
    if service == "learner":
        wait_until(lambda: not up.running(), 2 * STOPPED_WITHIN, "manami up to end with its learner")
        assert up.popen.returncode == 0 and summary(bare_robot)["outcome"] == "finished", up.log_text()
        assert_replays(bare_robot)
        return
    wait_until(lambda: starts(bare_robot, service) == 2, 30, f"{service} to be started again")
    assert f"{service} ended with exit code 0" in up.log_text()
    up.signal(signal.SIGTERM)
    wait_until(lambda: not up.running(), 2 * STOPPED_WITHIN, "manami up to stop")
    assert up.popen.returncode == 0, up.log_text()
    assert summary(bare_robot)["exit_codes"] == {name: 0 for name in SERVICES}
    assert_replays(bare_robot)


@pytest.mark.slow
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("to", ["launcher", "group"])
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
@pytest.mark.process
def test_a_signal_to_manami_up_or_its_process_group_ends_everything_with_exit_code_0(
    bare_robot: TestRobot, mode: str, to: str, signum: int
) -> None:
    up = bare_robot.spawn(
        "up", *MODES[mode], "--steps", "0", "--listen", bare_robot.endpoint, *LONG_WAITS, name="up", read_stdout=False
    )
    wait_until(lambda: len(bare_robot.steps()) >= 2 and len(children(up)) == len(SERVICES), 60, "two steps")
    pids = [up.pid, *children(up).values()]
    if to == "group":  # as `timeout` or a terminal's Ctrl-C send it: every process at once
        for pid in pids:
            os.kill(pid, signum)
    else:
        os.kill(up.pid, signum)
    assert ended_within(pids, STOPPED_WITHIN), [p for p in pids if alive(p)]
    up.popen.wait()
    assert up.popen.returncode == 0, up.log_text()
    assert summary(bare_robot)["exit_codes"] == {name: 0 for name in SERVICES}
    assert sum(summary(bare_robot)["restarts"].values()) == 0  # stopping, nothing is started again
    for name in SERVICES:
        assert "Traceback" not in (bare_robot.data / "logs" / f"{name}.log").read_text(), name
    assert_replays(bare_robot)


@pytest.mark.slow
@pytest.mark.process
@pytest.mark.parametrize(("to", "when"), [("group", "acting"), ("group", "sensing"), ("every process", "sensing")])
def test_a_stop_while_a_step_is_under_way_neither_logs_nor_learns_that_step(
    bare_robot: TestRobot, to: str, when: str
) -> None:
    """SIGINT to ``manami up``'s process group (a terminal's Ctrl-C), or to every process at once, while
    step 2 is under way: its action sent (``acting``), or its talk asked for (``sensing``; the simulated
    sensors hear the person from the participant, which may be ending too). The services' ending must
    not reach the learner as step 2 with its sensors missing: the log holds whole steps only, the
    learner says which step it dropped, and the saved state is the log's."""
    up = ServiceProcess(
        "up",
        bare_robot.argv("up", *PACED, "--steps", "0", "--listen", bare_robot.endpoint, *LONG_WAITS)
        + ["--config", str(bare_robot.config)],
        log_path=bare_robot.logs / "up.log",
        env=bare_robot.env,
        cwd=ROOT,
        own_group=True,  # as a terminal runs a command: its own process group, Ctrl-C sent to all of it
    )
    bare_robot.processes.append(up)
    wait_until(lambda: len(children(up)) == len(SERVICES), 60, "every service")
    with BusRobots(bare_robot.endpoint) as heard:

        def under_way() -> bool:
            actions, requests, _ = heard.heard(bare_robot.id)
            if when == "acting":
                return any(a.step == 2 for a in actions)
            return any(r.step == 2 and r.sensor == "talk" for r in requests)

        wait_until(under_way, 60, f"step 2 {when}")
        pids = [up.pid, *children(up).values()]
        if to == "group":
            os.killpg(up.pid, signal.SIGINT)
        else:
            for pid in pids:
                os.kill(pid, signal.SIGINT)
        assert ended_within(pids, STOPPED_WITHIN), [p for p in pids if alive(p)]
    up.popen.wait()
    assert up.popen.returncode == 0, up.log_text()
    records = bare_robot.steps()
    assert [r.step for r in records] == [1], records
    assert not records[0].degraded and not records[0].missing_actuators, records
    learner_log = (bare_robot.data / "logs" / "learner.log").read_text()
    # the learner heard its stop first, or (every process signalled at once, on a busy machine) the
    # sensors' tokens going first: either way step 2 was dropped, and the log says which
    dropped = ("stopped during step 2: it is not learned nor logged", "the robot went away during step 2")
    assert any(line in learner_log for line in dropped), learner_log
    assert summary(bare_robot)["exit_codes"] == {name: 0 for name in SERVICES}
    assert_replays(bare_robot)


@pytest.mark.process
def test_a_stop_that_needs_sigkill_makes_manami_up_exit_non_zero_and_say_so(bare_robot: TestRobot) -> None:
    """With 1 ms to end after SIGTERM (up.stop_timeout) no service makes it: each is killed, and `manami up`
    says which and exits 1 (a clean stop needs no SIGKILL; docs/robot.md)."""
    up = bare_robot.spawn(
        "up",
        "--steps",
        "0",
        "--listen",
        bare_robot.endpoint,
        "--set",
        "up.stop_timeout=0.001",
        name="up",
        read_stdout=False,
    )
    wait_until(lambda: len(bare_robot.steps()) >= 1 and len(children(up)) == len(SERVICES), 60, "a step")
    up.signal(signal.SIGTERM)
    up.popen.wait(timeout=60)
    errors = up.log_text()
    assert up.popen.returncode == 1, errors
    # each overran the 1 ms: killed, or ended only while its stacks were being written (ServiceProcess.stop)
    (line,) = (line for line in errors.splitlines() if "did not end within 0.001 s of SIGTERM" in line)
    overran = line.removeprefix("manami up: ").split(" did not end")[0].split(", ")
    assert "learner" in overran and set(overran) <= set(SERVICES), line
    assert line.endswith("(up.stop_timeout): stacks in their logs, then killed (SIGKILL) if still running"), line
