"""One session per data folder, as real processes: a second ``manami up``, ``manami run learner`` or
learner host on a folder in use is refused at once, naming it and its holder, and the first session's
log stays its own; a lock left by a killed session is taken over, and that is said. An error a
restart cannot fix (a seed mismatch on resume) stops ``manami up`` at once, naming the service."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap

import pytest

from services.learner.folderlock import LOCK_FILE, FolderLock
from services.testing import ROOT, TestRobot, wait_until
from services.up.processes import accepts_connections, free_port

pytestmark = pytest.mark.process


def lines(text: str) -> list[str]:
    return [line for line in text.splitlines() if line.strip()]


def up(robot: TestRobot, *args: str) -> list[str]:
    """``manami up ARGS`` with the robot's config (``TestRobot.manami`` gives ``up`` none of its own)."""
    return ["up", "--config", str(robot.config), *args]


@pytest.mark.slow
def test_a_second_session_on_a_data_folder_is_refused_and_the_first_logs_only_its_own_steps(
    bare_robot: TestRobot,
) -> None:
    first = bare_robot.spawn("up", "--paced", "--steps", "3", "--listen", bare_robot.endpoint, name="first")
    wait_until(lambda: len(bare_robot.steps()) >= 1, 60, "the first session's first step")
    other = f"tcp/127.0.0.1:{free_port()}"
    holder = f"{bare_robot.data} is in use by another session (pid {first.pid}, `manami up`, since "
    second = bare_robot.manami(*up(bare_robot, "--paced", "--steps", "3", "--listen", other), check=False, timeout=30)
    assert second.returncode == 1, second.stdout + second.stderr
    assert second.stdout == ""
    (line,) = lines(second.stderr)
    assert line.startswith(f"manami up: {holder}"), line
    assert line.endswith("one session per data folder; stop that one first, or choose another data folder")
    assert not accepts_connections(other)  # refused before it started anything
    learner = bare_robot.manami("run", "learner", "--set", "learner.steps=1", check=False, timeout=30)
    assert learner.returncode == 78, learner.stdout + learner.stderr
    assert lines(learner.stderr)[-1].startswith(f"manami learner: {holder}"), learner.stderr
    out, _ = first.popen.communicate(timeout=90)
    assert first.popen.returncode == 0
    assert [r.step for r in bare_robot.steps()] == [1, 2, 3]
    assert [line.split()[1] for line in out.decode().splitlines() if line.startswith("step ")] == ["1", "2", "3"]
    assert (bare_robot.data / LOCK_FILE).read_bytes() == b""  # let go at its end


def test_a_lock_left_by_a_killed_session_is_taken_over_and_that_is_said(bare_robot: TestRobot) -> None:
    holding = subprocess.Popen(
        [
            sys.executable,
            "-c",
            textwrap.dedent(f"""
                import sys, time
                from services.learner.folderlock import FolderLock
                FolderLock({str(bare_robot.data)!r}, "manami up").acquire()
                print("held", flush=True)
                time.sleep(120)
            """),
        ],
        stdout=subprocess.PIPE,
        cwd=ROOT,
    )
    try:
        assert holding.stdout is not None and holding.stdout.readline() == b"held\n"
        refused = bare_robot.manami(*up(bare_robot, "--steps", "2", "--listen", bare_robot.endpoint), check=False)
        assert refused.returncode == 1 and f"(pid {holding.pid}, `manami up`, since " in refused.stderr
    finally:
        holding.send_signal(signal.SIGKILL)
        holding.communicate()
    result = bare_robot.manami(*up(bare_robot, "--steps", "2", "--listen", bare_robot.endpoint), timeout=60)
    said = [line for line in lines(result.stderr) if "taking it over" in line]
    assert said and said[0].startswith(
        f"manami up: {bare_robot.data}: the session before (pid {holding.pid}, `manami up`, since "
    ), result.stderr
    assert [r.step for r in bare_robot.steps()] == [1, 2]


def test_a_learner_host_whose_robot_folder_is_in_use_stops_at_once_naming_it(robot: TestRobot) -> None:
    folder = robot.data / "r1"
    with FolderLock(folder, "manami run learner"):
        refused = robot.manami("run", "learner", "--robots", "r1", "--set", "learner.steps=1", check=False, timeout=30)
    assert refused.returncode == 78, refused.stdout + refused.stderr
    assert f"robot r1: cannot open its session: {folder} is in use by another session (pid {os.getpid()}" in (
        refused.stderr
    )
    assert lines(refused.stderr)[-1].startswith(f"manami learner: {folder} is in use by another session"), (
        refused.stderr
    )


def test_a_seed_mismatch_on_resume_is_said_once_and_not_retried(bare_robot: TestRobot) -> None:
    bare_robot.manami(*up(bare_robot, "--steps", "2", "--listen", bare_robot.endpoint), timeout=60)
    resumed = bare_robot.manami(
        *up(bare_robot, "--steps", "2", "--listen", bare_robot.endpoint, "--set", "learner.seed=5"), check=False
    )
    assert resumed.returncode == 1
    (line,) = lines(resumed.stderr)
    assert line == (
        "manami up: learner stopped, and a restart would not help: cannot resume: learner.seed is 5 here, 0 in"
        f" the checkpoint {bare_robot.data / 'learner-frac.json'}. To resume with the checkpoint's values give"
        f" --set learner.resume=override; or use another data folder (in {bare_robot.data / 'logs' / 'learner.log'})"
    )
    assert "started again" not in resumed.stdout + resumed.stderr
    assert [r.step for r in bare_robot.steps()] == [1, 2]


def test_a_session_without_emotion_consent_starts_no_vision_and_logs_the_term_as_not_sensed(
    bare_robot: TestRobot,
) -> None:
    result = bare_robot.manami(
        *up(bare_robot, "--steps", "2", "--listen", bare_robot.endpoint, "--consent", "camera,audio"), timeout=60
    )
    assert "manami up: consent camera,audio: not sensed: emotion (vision not started); camera on" in result.stdout
    assert "vision" not in next(line for line in result.stdout.splitlines() if line.startswith("manami up: router"))
    assert not (bare_robot.data / "logs" / "vision.log").exists()
    assert "starting without" not in (bare_robot.data / "logs" / "learner.log").read_text()  # it waited for nobody
    records = bare_robot.steps()
    assert [r.step for r in records] == [1, 2]
    # the emotion term is 0 and says why; no step is degraded, nor did the learner wait for vision
    assert all(r.emotion is None and r.not_sensed == ("emotion",) and not r.degraded for r in records), records
    refused = bare_robot.manami(*up(bare_robot, "--steps", "1", "--consent", "camera"), check=False, timeout=30)
    assert refused.returncode == 2 and lines(refused.stderr) == [
        "manami up: no consent to audio: the talk length is the main reward, so this participant cannot be run on"
        " the robot (record their consent with `manami participants consent P --consent audio,...` if they gave it)"
    ]
