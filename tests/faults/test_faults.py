"""The fault scenarios, run for real in quick mode: real processes, SIGKILL, restarts, a cut veth
link between two network namespaces. Every step once; recovery within generous bounds."""

from __future__ import annotations

import json
import subprocess
import sys

import msgspec
import pytest

from services.faults import SCENARIOS, load
from services.faults.report import FaultReport, table
from services.faults.session import PROBLEM, check_session
from services.learner.persistence import load_learner
from services.sim import run_offline_session
from services.testing import ROOT, TwoHosts


def assert_whole(report: FaultReport, faults: int) -> None:
    assert report.faults_injected == faults, report
    assert (report.steps_lost, report.steps_duplicated) == (0, 0), report.notes
    assert PROBLEM not in report.notes and "FAILED" not in report.notes, report.notes
    assert len(report.recovery_seconds) == faults


@pytest.mark.slow
@pytest.mark.process
def test_learner_killed_at_every_phase_of_a_step_resumes_exactly(tmp_path) -> None:
    report = load("learner-kill")(tmp_path, True)
    assert_whole(report, 6)
    for moment in ("acting", "talk wait", "distance wait", "emotion wait", "settling", "after a step"):
        assert f"1 x {moment}" in report.notes
    # each kill is followed by a step of the restarted learner, and 3 more at the end
    assert report.steps_completed >= 6 + 3
    assert max(report.recovery_seconds) < 20  # a Python start and a step's first message; about 2 s here


@pytest.mark.slow
@pytest.mark.process
def test_every_service_and_the_router_killed_and_restarted(tmp_path) -> None:
    report = load("service-restart")(tmp_path, True)
    assert_whole(report, 7)
    for sensor in ("audio", "range", "vision"):
        assert f"{sensor}: " in report.notes
    # the learner went on while a sensor or an actuator was away, degraded or with the action not done
    for target, what in (("audio", "degraded"), ("motion", "without motion")):
        line = next(part for part in report.notes.split("; ") if part.startswith(f"{target}: "))
        steps, shown = line.split(" steps while away (")[0].split(": ")[1], line.split("(")[1].split(" ")[0]
        assert int(steps) > 0 and shown == steps and what in line, line
    assert max(report.recovery_seconds) < 10  # measured: 0.02-0.4 s


@pytest.mark.slow
@pytest.mark.process
def test_a_frozen_service_is_dropped_after_the_lease_and_used_again_once_it_goes_on(tmp_path) -> None:
    report = load("service-hang")(tmp_path, True)
    assert_whole(report, 2)
    for target in ("vision", "motion"):
        line = next(part for part in report.notes.split("; ") if part.startswith(f"{target} frozen 5 s: "))
        steps, without = line.split(": ")[1].split(" steps (")
        assert int(steps) > 2 and without.startswith(f"{steps} without it"), line  # the rest went on
    assert max(report.recovery_seconds) < 10  # measured: 0.1-1.0 s


@pytest.mark.slow
@pytest.mark.netns
@pytest.mark.process
def test_manami_faults_runs_the_network_cut_and_prints_the_table(tmp_path) -> None:
    out = tmp_path / "faults.json"
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "services.cli",
            "faults",
            "network-cut",
            "--quick",
            "--json",
            str(out),
            "--work",
            str(tmp_path / "work"),
        ],
        capture_output=True,
        text=True,
        timeout=240,
        cwd=ROOT,
    )
    (report,) = msgspec.convert(json.loads(out.read_text()), list[FaultReport])
    if TwoHosts.unavailable():
        assert result.returncode == 0 and "network-cut: skipped: " in result.stdout
        pytest.skip(report.notes)
    assert result.returncode == 0, result.stdout + result.stderr
    assert_whole(report, 2)
    assert "the learner waited for the robot 1 time(s)" in report.notes  # the 5 s cut outlived the lease
    assert max(report.recovery_seconds) < 10  # measured: 0.1-0.6 s
    header = result.stdout.splitlines()[0].split()
    assert header[:4] == ["scenario", "faults", "steps", "lost"]
    assert any(line.startswith("network-cut ") for line in result.stdout.splitlines())
    assert not [n for n in (tmp_path / "work").iterdir() if n.name.startswith("mn")]


def test_every_registered_scenario_loads() -> None:
    assert {"learner-kill", "service-restart", "service-hang", "network-cut"} <= set(SCENARIOS)
    for name in SCENARIOS:
        assert callable(load(name))
    with pytest.raises(ValueError, match="no fault scenario 'nope'; there are learner-kill"):
        load("nope")


@pytest.fixture
def session(tmp_path):
    run_offline_session("frac", steps=8, seed=0, data_dir=tmp_path, checkpoint_every=1)
    return tmp_path, (tmp_path / "steps-frac.jsonl").read_bytes().splitlines(keepends=True)


@pytest.mark.parametrize(
    ("doctor", "lost", "duplicated", "problem"),
    [
        (lambda lines: lines, 0, 0, None),
        (lambda lines: lines[:3] + lines[4:], 1, 0, "steps [4] are in the learner state but not in the log"),
        (lambda lines: lines[:4] + [lines[3]] + lines[4:], 0, 1, "step numbers logged twice: [4]"),
        (lambda lines: lines[:-1] + [lines[-1][:30]], 2, 0, "half-written"),  # torn, so step 8 missing too
    ],
    ids=["whole", "lost", "twice", "torn"],
)
def test_a_session_check_counts_lost_twice_and_torn_steps(session, doctor, lost, duplicated, problem) -> None:
    folder, lines = session
    (folder / "steps-frac.jsonl").write_bytes(b"".join(doctor(lines)))
    check = check_session(folder, checkpoints=[load_learner(folder / "learner-frac.json")])
    assert (check.steps, check.lost, check.duplicated) == (8 - (lost > 0), lost, duplicated)
    assert (problem is None) == (not check.problems) and (problem is None or problem in check.problems[0])


def test_a_state_the_log_does_not_lead_to_is_found(session) -> None:
    folder, _ = session
    other = folder / "other"  # another session of as many steps: its state is not this log's
    run_offline_session("frac", steps=8, seed=5, data_dir=other, checkpoint_every=1)
    (folder / "learner-frac.json").write_bytes((other / "learner-frac.json").read_bytes())
    check = check_session(folder)
    assert check.lost == check.duplicated == 0
    assert check.problems and check.problems[0].startswith("the final state is not the one the log leads to: Q-table")


def test_the_table_has_a_total_row_and_the_notes() -> None:
    text = table(
        [
            FaultReport(name="a", faults_injected=2, steps_completed=10, recovery_seconds=[0.5, 1.5]),
            FaultReport(
                name="bb",
                faults_injected=1,
                steps_completed=5,
                bad_inputs_tried=100,
                bad_inputs_rejected=100,
                recovery_seconds=[3.0],
                notes="one note",
            ),
        ]
    )
    rows = [line.split() for line in text.splitlines()]
    assert rows[2] == ["a", "2", "10", "0", "0", "0", "0", "1.00", "s", "1.50", "s"]
    assert rows[5] == ["total", "3", "15", "0", "0", "100", "100", "1.50", "s", "3.00", "s"]
    assert text.endswith("bb: one note")
