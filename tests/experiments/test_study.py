"""The protocol: counterbalanced parts, data kept apart, a pause between, resume and redo without loss."""

import json
import sys
import textwrap

import pytest

from services.common.consent import SCOPES
from services.experiments.runners import RobotRunner, SimulatedRunner
from services.experiments.study import (
    StudyError,
    add_participant,
    load_session,
    order_for,
    participant_seed,
    run_participant,
)
from services.learner.persistence import load_learner
from services.learner.folderlock import LOCK_FILE, FolderInUse, FolderLock
from protocol.steplog import read_steps


@pytest.mark.parametrize(
    ("participant", "order"), [("P01", "AB"), ("P02", "BA"), ("S03", "AB"), ("p10", "BA"), ("lab-7", "AB")]
)
def test_order_is_counterbalanced_by_participant_number(participant, order):
    assert order_for(participant) == order


def test_a_group_of_six_is_balanced():
    orders = [order_for(f"S0{i}") for i in range(1, 7)]
    assert orders.count("AB") == orders.count("BA") == 3


def test_order_needs_a_number_or_an_override():
    with pytest.raises(StudyError, match="ends in no number"):
        order_for("alice")
    assert order_for("alice", "ba") == "BA"


class Pauses:
    def __init__(self):
        self.calls = []

    def __call__(self, seconds, say):
        self.calls.append(seconds)


def test_both_parts_run_in_order_with_data_apart(tmp_path):
    pauses, said = Pauses(), []
    runner = SimulatedRunner(25, person_seed=participant_seed("P02") + 1)
    record = run_participant(
        tmp_path, "P02", runner, duration_seconds=600, pause_seconds=90, say=said.append, pause=pauses
    )
    assert record.order == "BA" and [p.part for p in record.parts] == ["B", "A"]
    assert pauses.calls == [90]  # one pause, between the parts
    assert said.index("P02 part B: q, 25 simulated steps") < said.index("P02 part A: frac, 25 simulated steps")
    for part, algorithm in (("A", "frac"), ("B", "q")):
        folder = tmp_path / "P02" / f"{part}-{algorithm}"
        assert sorted(p.name for p in folder.iterdir()) == [
            f"learner-{algorithm}.json",
            LOCK_FILE,  # empty: the session let it go
            f"steps-{algorithm}.jsonl",
        ]
        assert (folder / LOCK_FILE).read_bytes() == b""
        records = list(read_steps(folder / f"steps-{algorithm}.jsonl"))
        assert len(records) == 25 and {r.algorithm for r in records} == {algorithm}
        assert load_learner(folder / f"learner-{algorithm}.json").algorithm == algorithm
    saved = json.loads((tmp_path / "P02" / "session.json").read_text())
    assert saved["order"] == "BA" and saved["runner"] == "simulated" and saved["duration_seconds"] == 600
    assert [(p["part"], p["status"], p["steps"]) for p in saved["parts"]] == [("B", "done", 25), ("A", "done", 25)]
    assert saved["parts"][0]["started"] <= saved["parts"][0]["finished"] <= saved["parts"][1]["started"]
    assert {p["seed"] for p in saved["parts"]} == {participant_seed("P02") * 2, participant_seed("P02") * 2 + 1}


def test_a_participant_being_run_is_not_run_a_second_time_at_once(tmp_path):
    with FolderLock(tmp_path / "P01", "manami experiment run"):
        with pytest.raises(
            FolderInUse, match=f"{tmp_path / 'P01'} is in use by another session .*manami experiment run"
        ):
            run_participant(tmp_path, "P01", SimulatedRunner(5), pause_seconds=0)
    assert sorted(p.name for p in (tmp_path / "P01").iterdir()) == [LOCK_FILE]  # nothing of a session begun
    record = run_participant(tmp_path, "P01", SimulatedRunner(5), pause_seconds=0)  # once let go, it runs
    assert [p.steps for p in record.parts] == [5, 5]


def test_running_again_resumes_and_never_reruns_a_done_part(tmp_path):
    run_participant(tmp_path, "P01", SimulatedRunner(10), pause_seconds=0, say=lambda s: None)
    log = tmp_path / "P01" / "A-frac" / "steps-frac.jsonl"
    before = log.read_bytes()
    said = []
    record = run_participant(tmp_path, "P01", SimulatedRunner(10), pause_seconds=0, say=said.append)
    assert record.complete and log.read_bytes() == before
    assert said == ["P01 part A (frac) is done already (10 steps)", "P01 part B (q) is done already (10 steps)"]
    with pytest.raises(StudyError, match="already runs in order AB"):
        run_participant(tmp_path, "P01", SimulatedRunner(10), order="BA", say=lambda s: None)
    with pytest.raises(StudyError, match="part A is done"):
        run_participant(tmp_path, "P01", SimulatedRunner(10), redo="A", say=lambda s: None)


class Failing:
    """A runner whose second part breaks off after writing some data, like a crashed robot session."""

    name = "simulated"

    def __init__(self):
        self.inner = SimulatedRunner(8)
        self.calls = 0

    def describe(self, duration):
        return "8 steps"

    def run(self, algorithm, folder, duration, seed, say):
        self.calls += 1
        if self.calls == 2:
            folder.mkdir(parents=True)
            (folder / "steps-q.jsonl").write_text("")
            raise RuntimeError("the robot fell over")
        return self.inner.run(algorithm, folder, duration, seed, say)


def test_an_interrupted_part_is_kept_and_redone_only_when_asked(tmp_path):
    with pytest.raises(RuntimeError, match="fell over"):
        run_participant(tmp_path, "P03", Failing(), pause_seconds=0, say=lambda s: None)
    record = load_session(tmp_path, "P03")
    assert [(p.part, p.status) for p in record.parts] == [("A", "done"), ("B", "failed")]
    assert record.part("B").detail == "RuntimeError: the robot fell over"
    with pytest.raises(StudyError, match="pass --redo B"):
        run_participant(tmp_path, "P03", SimulatedRunner(8), pause_seconds=0, say=lambda s: None)
    record = run_participant(tmp_path, "P03", SimulatedRunner(8), pause_seconds=0, redo="B", say=lambda s: None)
    assert record.complete
    kept = list((tmp_path / "P03").glob("B-q.interrupted-*"))
    assert len(kept) == 1 and (kept[0] / "steps-q.jsonl").exists()


def test_bad_arguments_are_named(tmp_path):
    with pytest.raises(ValueError, match="participant id 'P 1'"):
        run_participant(tmp_path, "P 1", SimulatedRunner(5))
    with pytest.raises(StudyError, match=r"duration \(0 s\) must be > 0"):
        run_participant(tmp_path, "P01", SimulatedRunner(5), duration_seconds=0)
    with pytest.raises(ValueError, match="steps = 0"):
        SimulatedRunner(0)
    (tmp_path / "P09").mkdir()
    (tmp_path / "P09" / "session.json").write_text("{not json")
    with pytest.raises(StudyError, match="not a session record"):
        run_participant(tmp_path, "P09", SimulatedRunner(5))


def test_robot_runner_calls_manami_up():
    runner = RobotRunner(config="deploy/robot.toml")
    argv = runner.argv("q", tmp := __import__("pathlib").Path("data/study/P01/B-q"), 600)
    assert argv[:3] == [sys.executable, "-m", "services.cli"]
    assert argv[3:] == [
        "up",
        "--algorithm",
        "q",
        "--duration",
        "600",
        "--data",
        str(tmp),
        "--config",
        "deploy/robot.toml",
    ]
    # the part's seed from session.json seeds the robot's learner; a rehearsal paces the simulated person
    assert runner.argv("q", tmp, 600, seed=7)[3:] == [
        "up",
        "--algorithm",
        "q",
        "--duration",
        "600",
        "--data",
        str(tmp),
        "--set",
        "learner.seed=7",
        "--config",
        "deploy/robot.toml",
    ]
    rehearsal = RobotRunner(paced=True, person_seed=11)
    assert rehearsal.name == "rehearsal"
    assert rehearsal.argv("frac", tmp, 60, seed=3)[3:] == [
        "up",
        "--algorithm",
        "frac",
        "--duration",
        "60",
        "--data",
        str(tmp),
        "--set",
        "learner.seed=3",
        "--paced",
        "--set",
        "participant.seed=11",
    ]


FAKE_UP = textwrap.dedent("""
    import argparse, json, sys
    parser = argparse.ArgumentParser()
    parser.add_argument("command"); parser.add_argument("--algorithm"); parser.add_argument("--duration", type=float)
    parser.add_argument("--data"); parser.add_argument("--config"); parser.add_argument("--set", action="append")
    parser.add_argument("--consent")
    args = parser.parse_args()
    assert args.consent == "camera,audio,emotion,recording", args.consent  # P01's participant.json
    assert args.set == ["learner.seed=%d" % (2 * 207915 + (args.algorithm == "q"))], args.set  # P01
    if args.algorithm == "q":
        print("no robot here", file=sys.stderr); sys.exit(3)
    from pathlib import Path
    from services.sim.offline import run_offline_session
    run_offline_session(args.algorithm, steps=int(args.duration), data_dir=Path(args.data))
""")


@pytest.mark.process
def test_robot_runner_runs_a_real_process_and_reports_its_failure(tmp_path, capfd):
    script = tmp_path / "fake_manami.py"
    script.write_text(FAKE_UP)
    runner = RobotRunner(command=[sys.executable, str(script)], grace_seconds=60)
    add_participant(tmp_path / "study", "P01", consent=SCOPES)  # a child on the robot: their consent first
    with pytest.raises(RuntimeError, match="exited with code 3"):
        run_participant(tmp_path / "study", "P01", runner, duration_seconds=12, pause_seconds=0, say=lambda s: None)
    assert "no robot here" in capfd.readouterr().err
    record = load_session(tmp_path / "study", "P01")
    assert [(p.part, p.status, p.steps) for p in record.parts] == [("A", "done", 12), ("B", "failed", 0)]
    assert record.runner == "robot"


@pytest.mark.process
def test_robot_runner_that_overruns_is_stopped(tmp_path):
    script = tmp_path / "slow.py"
    script.write_text("import time\ntime.sleep(30)\n")
    runner = RobotRunner(command=[sys.executable, str(script)], grace_seconds=0.5)
    with pytest.raises(RuntimeError, match="still running 1.5 s after it started"):
        runner.run("frac", tmp_path / "part", 1, 0, lambda s: None)


@pytest.mark.process
def test_robot_runner_that_writes_no_log_fails(tmp_path):
    script = tmp_path / "quiet.py"
    script.write_text("")
    runner = RobotRunner(command=[sys.executable, str(script)])
    with pytest.raises(RuntimeError, match="wrote no step log"):
        runner.run("frac", tmp_path / "part", 1, 0, lambda s: None)


class CtrlC(SimulatedRunner):
    """A simulated part stopped by Ctrl-C after ``at`` steps, inside the session, as the terminal does it."""

    def __init__(self, steps, at, person_seed):
        super().__init__(steps, person_seed=person_seed)
        self.at = at

    def run(self, algorithm, folder, duration, seed, say):
        from services.sim.offline import run_offline_session

        def on_step(line):
            if int(line.split()[1]) == self.at:
                raise KeyboardInterrupt

        run_offline_session(
            algorithm, steps=self.steps, seed=seed, data_dir=folder, person_seed=self.person_seed, on_step=on_step
        )


def logged(folder, algorithm):
    return [
        (r.step, r.state, r.action, r.talk_seconds, r.distance_cm, r.emotion, r.reward, r.forgot)
        for r in read_steps(folder / f"steps-{algorithm}.jsonl")
    ]


def test_an_interrupted_part_is_recorded_at_its_step_and_continues_as_if_never_stopped(tmp_path):
    person = participant_seed("S01") + 1
    said = []
    with pytest.raises(KeyboardInterrupt):
        run_participant(tmp_path / "cut", "S01", CtrlC(100, 40, person), pause_seconds=0, say=said.append)
    part = load_session(tmp_path / "cut", "S01").part("A")
    assert (part.status, part.steps, part.describe()) == ("interrupted", 40, "interrupted at step 40")
    assert "S01 part A interrupted at step 40; `manami experiment run S01` continues it" in said
    said.clear()
    record = run_participant(tmp_path / "cut", "S01", SimulatedRunner(100, person_seed=person), say=said.append)
    assert said[0] == "S01 part A: continuing frac after step 40, 60 simulated steps to go"
    assert record.complete and [p.steps for p in record.parts] == [100, 100]
    # the same learner and the same (replayed) person: the continued part is the uninterrupted one
    run_participant(
        tmp_path / "whole", "S01", SimulatedRunner(100, person_seed=person), pause_seconds=0, say=lambda s: None
    )
    for part in ("A-frac", "B-q"):
        algorithm = part[2:]
        assert logged(tmp_path / "cut" / "S01" / part, algorithm) == logged(
            tmp_path / "whole" / "S01" / part, algorithm
        )
    # and the simulated questionnaire, which replays the person on the log, still answers
    SimulatedRunner(100, person_seed=person).answer(tmp_path / "cut" / "S01" / "A-frac", record.part("A").seed)


def test_flags_win_over_saved_ones_until_a_part_ran_with_them(tmp_path):
    said = []
    with pytest.raises(KeyboardInterrupt):
        run_participant(tmp_path, "S03", CtrlC(30, 5, None), pause_seconds=0, say=said.append)
    # A was interrupted; --redo A with other lengths: nothing else ran, so the flags win and are saved
    record = run_participant(
        tmp_path, "S03", SimulatedRunner(12), duration_seconds=3, pause_seconds=0, redo="A", say=said.append
    )
    assert "S03: --steps 12 (session.json: 30)" in said and "S03: --duration 3 (session.json: 600)" in said
    assert (record.steps_per_part, record.duration_seconds) == (12, 3)
    assert [p.steps for p in record.parts] == [12, 12]
    saved = load_session(tmp_path, "S03")
    assert (saved.steps_per_part, saved.duration_seconds) == (12, 3)
    # now that both parts ran with them, another length is refused, saying why; the pause always follows
    with pytest.raises(
        StudyError,
        match=r"^--steps 50 where session.json has 12: S03 part A \(done, 12 steps\) "
        "ran with the values saved in session.json, and parts that ran differently "
        "would not compare",
    ):
        run_participant(tmp_path, "S03", SimulatedRunner(50), say=lambda s: None)
    with pytest.raises(StudyError, match="this run uses the robot runner, session.json the simulated runner"):
        run_participant(tmp_path, "S03", RobotRunner(), say=lambda s: None)
    said.clear()
    run_participant(tmp_path, "S03", SimulatedRunner(12), pause_seconds=5, say=said.append)
    assert "S03: --pause 5 (session.json: 0)" in said and load_session(tmp_path, "S03").pause_seconds == 5


@pytest.mark.parametrize(
    ("seconds", "every", "said"),
    [
        (
            3,
            1.0,
            [
                "pause: 3 s left before the next part",
                "pause: 2 s left before the next part",
                "pause: 1 s left before the next part",
                "pause: over",
            ],
        ),
        (
            25,
            10.0,
            [
                "pause: 25 s left before the next part",
                "pause: 15 s left before the next part",
                "pause: 5 s left before the next part",
                "pause: over",
            ],
        ),
    ],
)
def test_the_pause_counts_down_every_second(seconds, every, said):
    from services.experiments.study import countdown

    slept, lines = [], []
    countdown(seconds, lines.append, sleep=slept.append, every=every)
    assert slept == [1.0] * seconds and lines == said


def test_the_reports_design_gives_a_simulated_part_in_steps_and_a_robots_in_seconds(tmp_path):
    import msgspec

    from services.experiments.report import part_length

    record = run_participant(tmp_path, "P01", SimulatedRunner(5), pause_seconds=0)
    assert part_length(record) == "5 steps"  # not its unused 600 s
    assert part_length(msgspec.structs.replace(record, runner="robot")) == "600 s"
