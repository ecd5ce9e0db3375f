"""A study participant's two parts on the real multi-process robot (``manami up``), then the figures."""

import json
import subprocess

import pytest

from protocol.steplog import read_steps
from services.learner.persistence import load_learner

#: both parts of a study run on manami up in real time: 20-50 s each on 2 loaded cores
pytestmark = [pytest.mark.slow, pytest.mark.process, pytest.mark.timeout(240)]


def consented(robot, study, participant: str) -> None:
    """A participant on record with every consent scope: a robot part runs only so."""
    add = robot.argv("participants", "add", "--study", str(study), "--id", participant, "--consent", "all")
    subprocess.run(add, capture_output=True, text=True, timeout=60, env=robot.env, check=True)


def test_both_parts_run_on_manami_up_and_feed_the_figures(bare_robot):
    study = bare_robot.folder / "study"
    consented(bare_robot, study, "P02")
    result = bare_robot.manami(
        "experiment",
        "run",
        "P02",
        "--study",
        str(study),
        "--duration",
        "4",
        "--pause",
        "0",
        "--config",
        str(bare_robot.config),
        "--questionnaire",
        "skip",
        timeout=240,
    )
    session = json.loads((study / "P02" / "session.json").read_text())
    assert session["order"] == "BA"
    for part, algorithm in (("A", "frac"), ("B", "q")):
        folder = study / "P02" / f"{part}-{algorithm}"
        records = list(read_steps(folder / f"steps-{algorithm}.jsonl"))
        assert len(records) >= 3, result.stdout
        assert [r.step for r in records] == list(range(1, len(records) + 1))
        assert {r.algorithm for r in records} == {algorithm}
        saved = load_learner(folder / f"learner-{algorithm}.json")
        assert saved.step == len(records)
    figures = subprocess.run(
        bare_robot.argv("figures", "--study", str(study)), capture_output=True, text=True, timeout=120, check=True
    )
    assert (study / "figures" / "fig7-q-tables.png").stat().st_size > 0, figures.stdout
    assert (study / "figures" / "fig8-talk.png").stat().st_size > 0


def test_ctrl_c_in_a_robot_part_records_it_interrupted_at_its_step_and_it_continues(bare_robot):
    """Ctrl-C in the middle of part A on `manami up`: part A is interrupted at the step it reached (not
    'failed 0 steps'), nothing prints a traceback, and running the command again continues it."""
    import signal

    from services.testing import wait_until

    study = bare_robot.folder / "study"
    consented(bare_robot, study, "P05")
    folder = study / "P05" / "A-frac"
    command = (
        "experiment",
        "run",
        "P05",
        "--study",
        str(study),
        "--duration",
        "6",
        "--pause",
        "0",
        "--questionnaire",
        "skip",
    )
    first = bare_robot.spawn(*command, name="experiment")
    log = folder / "steps-frac.jsonl"
    wait_until(lambda: log.exists() and len(log.read_bytes().splitlines()) >= 20, 60, "20 steps of part A")
    first.signal(signal.SIGINT)
    wait_until(lambda: not first.running(), 60, "the experiment to stop on Ctrl-C")
    out, _ = first.popen.communicate(timeout=10)
    assert first.popen.returncode == 130
    errors = first.log_text()
    assert "Traceback" not in errors and "Exception ignored" not in errors, errors
    steps = len(list(read_steps(log)))
    session = json.loads((study / "P05" / "session.json").read_text())
    assert [(p["part"], p["status"], p["steps"]) for p in session["parts"]] == [
        ("A", "interrupted", steps),
        ("B", "pending", 0),
    ]
    assert "manami up: stopped (Ctrl-C or SIGTERM):" in out.decode()  # manami up stopped cleanly, with its summary
    status = subprocess.run(
        bare_robot.argv("experiment", "status", "--study", str(study)),
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    ).stdout
    assert f"interrupted at step {steps}" in status
    again = bare_robot.manami(*command, timeout=240)
    assert f"P05 part A: continuing frac after step {steps}" in again.stdout
    records = list(read_steps(log))
    assert [r.step for r in records] == list(range(1, len(records) + 1)) and len(records) > steps
    session = json.loads((study / "P05" / "session.json").read_text())
    assert [p["status"] for p in session["parts"]] == ["done", "done"]
    verified = subprocess.run(bare_robot.argv("verify", str(folder)), capture_output=True, text=True, timeout=60)
    assert verified.returncode == 0 and "belong together" in verified.stdout, verified.stdout


def test_a_rehearsal_runs_both_parts_in_real_time_with_the_simulated_person(bare_robot):
    study = bare_robot.folder / "study"
    result = bare_robot.manami(
        "experiment",
        "run",
        "P06",
        "--study",
        str(study),
        "--paced",
        "--duration",
        "15",
        "--pause",
        "0",
        "--config",
        str(bare_robot.config),
        "--questionnaire",
        "skip",
        timeout=240,
    )
    session = json.loads((study / "P06" / "session.json").read_text())
    assert session["runner"] == "rehearsal" and [p["status"] for p in session["parts"]] == ["done", "done"]
    assert "15 s rehearsed in real time with the simulated person" in result.stdout
    for part, algorithm in (("A", "frac"), ("B", "q")):
        records = list(read_steps(study / "P06" / f"{part}-{algorithm}" / f"steps-{algorithm}.jsonl"))
        # paced: a step lasts as long as the person talks (at least a 3 s window when they talk at all)
        talked = sum(r.talk_seconds or 0 for r in records)
        assert 1 <= len(records) and talked <= 15 + 12, [(r.step, r.talk_seconds) for r in records]
        assert records[-1].time - records[0].time >= sum(r.talk_seconds or 0 for r in records[:-1]) - 1
