"""The robot as real processes on loopback: manami up, the learner fed by inject, a sensor killed
mid-session, bad payloads on every key, two launchers, record and replay."""

from __future__ import annotations

import json
import re
import signal
import time

import msgspec
import pytest

from services.up.command import PLAIN_TCP
from services.testing import TestRobot, wait_until
from protocol import keys
from protocol.codec import decode_json
from protocol.messages import ServiceStatus, StepRecord
from services.learner.algorithms import make_learner
from services.learner.persistence import load_learner
from services.learner.replay import replay
from services.learner.verify import verify_session
from services.learner.scoring import distance_score, emotion_score, talk_score
from services.audio import speech_sample
from services.audio.vad import SILERO_VAD

pytestmark = [pytest.mark.slow, pytest.mark.process]

SERVICES = ("participant", "audio", "range", "vision", "motion", "voice")


def assert_whole_log(records: list[StepRecord], steps: int) -> None:
    assert [r.step for r in records] == list(range(1, steps + 1))
    for before, after in zip(records, records[1:]):
        assert after.state == before.next_state  # S_t inherits S_{t+1}
    for record in records:
        expected = talk_score(record.talk_seconds) + distance_score(record.distance_cm) + emotion_score(record.emotion)
        assert record.score == expected


def test_manami_up_runs_30_steps_and_leaves_a_whole_log(bare_robot: TestRobot) -> None:
    result = bare_robot.manami(
        "up", "--config", str(bare_robot.config), "--steps", "30", "--listen", bare_robot.endpoint, timeout=120
    )
    step_lines = [line for line in result.stdout.splitlines() if line.startswith("step ")]
    assert len(step_lines) == 30, result.stdout
    assert result.stdout.splitlines()[1] == PLAIN_TCP  # after the banner: it says it is a development set-up
    records = bare_robot.steps()
    assert_whole_log(records, 30)
    assert not any(r.degraded or r.missing_actuators for r in records), [r for r in records if r.degraded]
    assert all(r.robot == bare_robot.id for r in records)
    learner = load_learner(bare_robot.data / "learner-frac.json")
    assert learner.step == 30 and learner.state == records[-1].next_state
    logs = sorted(p.name for p in (bare_robot.data / "logs").iterdir())
    assert logs == sorted(f"{n}.log" for n in ("router", "learner", *SERVICES))


def test_ctrl_c_stops_every_process_and_keeps_what_was_saved(bare_robot: TestRobot) -> None:
    launcher = bare_robot.spawn("up", "--listen", bare_robot.endpoint, "--steps", "0", name="up")
    wait_until(lambda: len(bare_robot.steps()) >= 20, 60, "20 steps")
    launcher.signal(signal.SIGINT)
    wait_until(lambda: not launcher.running(), 30, "manami up to stop on Ctrl-C")
    assert launcher.popen.returncode == 0
    out, _ = launcher.popen.communicate(timeout=10)
    records = bare_robot.steps()
    rewards = [r.reward for r in records]
    summary = out.decode().splitlines()[-5:]  # the closing summary, from the step log
    assert summary[0] == (
        f"manami up: stopped (Ctrl-C or SIGTERM): {len(records)} steps this run (steps 1-{len(records)}), mean reward "
        f"{sum(rewards) / len(rewards):+.2f}, {sum(r.forgot for r in records)} forgetting events"
    ), out
    assert summary[1:4] == ["  degraded steps: 0", "  actions not done: none", "  restarts: none"]
    assert summary[4].startswith(f"  data: {bare_robot.data} ")
    logs = bare_robot.data / "logs"
    for name in ("router", "learner", *SERVICES):
        assert "Traceback" not in (logs / f"{name}.log").read_text(), name
    assert "learner stopped after" in (logs / "learner.log").read_text()
    records = bare_robot.steps()
    assert_whole_log(records, len(records))
    learner = load_learner(bare_robot.data / "learner-frac.json")
    assert learner.step == records[-1].step and learner.state == records[-1].next_state


# Hand-computed from docs/design.md's rules (talk, distance, emotion -> s -> S' -> r; Q update eq. 1/2):
#  step S  talk dist emotion   s          S' r    Q[S][col] after the step
#   1   1  9    35   happy     1+1+2=4    3  +10  0.9*(10 + 0.5*0)  = 9
#   2   3  0    150  angry     0-2-2=-4   0  -10  0.9*(-10 + 0.5*0) = -9
#   3   0  6    100  no_face   1+0+0=1    2  +5   0.9*(5 + 0.5*0)   = 4.5
#   4   2  12   20   neutral   2+2+1=5    3  +10  0.9*(10 + 0.5*max(Q[3])=0) = 9
#   5   3  3    50   (none)    0+0+0=0    1  -5   Q[3][c5] + 0.9*(-5 + 0.5*9 - Q[3][c5]):
#                                                 -1.35 if c5 is step 2's column (Q was -9), else -0.45
SCRIPTED = [
    (9.0, 35.0, "happy"),
    (0.0, 150.0, "angry"),
    (6.0, 100.0, "no_face"),
    (12.0, 20.0, "neutral"),
    (3.0, 50.0, None),
]


def reading_script(readings: list[tuple[float, float, str | None]], alive: str = '["audio", "range", "vision"]') -> str:
    lines = [f"alive = {alive}", "hold = 1.0"]
    for step, (talk, distance, emotion) in enumerate(readings, start=1):
        lines += ["[[message]]", 'key = "audio/talk"', 'type = "talk"', f"step = {step}", f"seconds = {talk}"]
        lines += ["[[message]]", 'key = "range/distance"', 'type = "distance"', f"step = {step}", f"cm = {distance}"]
        lines += ["[[message]]", 'key = "vision/emotion"', 'type = "emotion"', f"step = {step}"]
        if emotion is not None:  # no emotion field: the reading says "none by the deadline"
            lines.append(f'emotion = "{emotion}"')
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("algorithm", ["frac", "q"])
def test_learner_fed_by_inject_gives_the_hand_computed_states_rewards_and_q_table(robot: TestRobot, algorithm) -> None:
    learner = robot.start(
        "learner", learner__algorithm=algorithm, learner__steps=5, learner__wait_for=["audio", "range", "vision"]
    )
    robot.inject(reading_script(SCRIPTED))
    wait_until(lambda: not learner.running(), 30, "the learner to finish its 5 steps")
    assert learner.popen.returncode == 0, learner.log_text()
    records = robot.steps(algorithm)
    assert [r.state for r in records] == [1, 3, 0, 2, 3]
    assert [r.next_state for r in records] == [3, 0, 2, 3, 1]
    assert [r.score for r in records] == [4, -4, 1, 5, 0]
    assert [r.reward for r in records] == [10, -10, 5, 10, -5]
    assert [r.degraded_sensors for r in records] == [(), (), (), (), ("vision",)]
    assert [(r.talk_seconds, r.distance_cm, r.emotion) for r in records] == SCRIPTED

    state = load_learner(robot.data / f"learner-{algorithm}.json")
    column = [r.category if algorithm == "frac" else state.catalogue.index_of[r.action] for r in records]
    expected = [[0.0] * len(state.q[0]) for _ in range(4)]
    expected[1][column[0]] = 9.0
    expected[3][column[1]] = -9.0
    expected[0][column[2]] = 4.5
    expected[2][column[3]] = 9.0
    expected[3][column[4]] = -1.35 if column[4] == column[1] else -0.45
    assert state.q.ravel().tolist() == pytest.approx([v for row in expected for v in row])
    assert (state.step, state.state, state.penalty_count) == (5, 1, 1)


def test_a_killed_sensor_gives_degraded_steps_and_is_used_again_once_back(robot: TestRobot) -> None:
    services = {name: robot.start(name) for name in SERVICES}
    robot.start("learner", learner__step_interval=0.05)
    wait_until(lambda: len(robot.steps()) >= 5, 30, "5 steps")
    assert not any(r.degraded for r in robot.steps())
    services["range"].kill()
    killed_at = len(robot.steps())
    wait_until(lambda: sum("range" in r.degraded_sensors for r in robot.steps()) >= 5, 30, "5 steps without range")
    services["range"] = robot.start("range", log_name="range-again")
    restarted_at = len(robot.steps())
    wait_until(
        lambda: not robot.steps()[-1].degraded and len(robot.steps()) > restarted_at + 3, 30, "steps with range again"
    )
    records = robot.steps()
    degraded = [r for r in records if r.degraded]
    assert all(r.degraded_sensors == ("range",) and r.distance_cm is None for r in degraded)
    assert all(r.talk_seconds is not None and r.emotion is not None for r in records)
    # degraded steps come only between the kill and the restart, then range is used again
    assert min(r.step for r in degraded) > killed_at - 1
    assert max(r.step for r in degraded) <= restarted_at + 1
    assert records[-1].distance_cm is not None
    # a dead sensor is not waited for: its liveliness token is gone, so those steps skip it at once
    gaps = [b.time - a.time for a, b in zip(records, records[1:]) if a.degraded and b.degraded]
    assert gaps and max(gaps) < 1.0, gaps
    assert_whole_log(records, len(records))


def _raw(message: dict) -> str:
    return f'raw_hex = "{msgspec.msgpack.encode(message).hex()}"'


def test_bad_payloads_on_every_key_are_dropped_and_counted(robot: TestRobot) -> None:
    for name in SERVICES:
        robot.start(name)
    robot.start("learner", learner__step_interval=0.05)
    wait_until(lambda: len(robot.steps()) >= 3, 30, "3 steps")
    r = robot.id
    listened = {  # key -> the services that listen to it
        "audio/talk": ["learner"],
        "range/distance": ["learner"],
        "vision/emotion": ["learner"],
        "motion/done": ["learner"],
        "voice/done": ["learner"],
        "learner/sense/talk": ["audio"],
        "learner/sense/distance": ["range"],
        "learner/sense/emotion": ["vision"],
        "participant/response": ["audio", "range", "vision"],
        "learner/action": ["motion", "voice", "participant"],
    }
    out_of_range = {
        "audio/talk": {"type": "talk", "robot": r, "step": 10**6, "seconds": float("nan")},
        "range/distance": {"type": "distance", "robot": r, "step": 10**6, "cm": -3.0},
        "vision/emotion": {"type": "emotion", "robot": r, "step": 10**6, "emotion": "bored"},
        "motion/done": {"type": "done", "robot": r, "step": -1, "service": "motion"},
        "voice/done": {"type": "done", "robot": "another_robot", "step": 10**6, "service": "voice"},
        "learner/sense/talk": {"type": "sense", "robot": r, "step": 10**6, "sensor": "talk", "timeout": -1.0},
        "learner/sense/distance": {"type": "sense", "robot": r, "step": 10**6, "sensor": "smell", "timeout": 1.0},
        "learner/sense/emotion": {
            "type": "sense",
            "robot": r,
            "step": 10**6,
            "sensor": "emotion",
            "timeout": float("inf"),
        },
        "participant/response": {
            "type": "response",
            "robot": r,
            "step": 10**6,
            "action": "x",
            "talk_seconds": 3.0,
            "distance_cm": float("nan"),
            "emotion": "happy",
            "engagement": 2.0,
        },
        "learner/action": {"type": "action", "robot": r, "step": 10**6, "category": -1, "action": {"id": "x"}},
    }
    bad_payloads = [
        'raw_hex = "c1"',
        'raw = "not a message"',
        _raw({"type": "status", "robot": r, "step": 1, "service": "x"}),
    ]
    script = ["hold = 0.0"]
    for key in listened:
        for payload in [*bad_payloads, _raw(out_of_range[key])]:
            script += ["[[message]]", f'key = "{key}"', payload]
    robot.inject("\n".join(script) + "\n")
    before = len(robot.steps())
    wait_until(lambda: len(robot.steps()) >= before + 3, 30, "3 more steps after the bad payloads")
    result = robot.manami("status", "--json", *("learner", *SERVICES))
    statuses = {s.service: s for s in (decode_json(line, ServiceStatus) for line in result.stdout.splitlines())}
    for key, services in listened.items():
        for service in services:
            assert statuses[service].dropped.get(f"manami/{r}/{key}") == 4, (service, key, statuses[service])
    assert all(p.running() for p in robot.processes)
    assert not any(record.degraded for record in robot.steps())


def test_two_launchers_sensors_on_one_the_learner_on_the_other(bare_robot: TestRobot, tmp_path) -> None:
    # the robot side hears a real conversation from a WAV file, with Silero VAD (the default detector)
    conversation = speech_sample.SAMPLE_WAV.verified()
    robot_side = bare_robot.spawn(
        "up",
        "--only",
        "router,audio,range,vision,motion,voice,participant",
        "--listen",
        bare_robot.endpoint,
        "--data",
        str(tmp_path / "robot"),
        "--set",
        "audio.backend=wav",
        "--set",
        f"audio.options.path={conversation}",
        name="robot-side",
    )
    for name in SERVICES:
        log = tmp_path / "robot" / "logs" / f"{name}.log"
        wait_until(
            lambda log=log, name=name: log.exists() and f"{name} up for robot" in log.read_text(),
            30,
            f"{name} on the robot side",
        )
    result = bare_robot.manami(
        "up",
        "--config",
        str(bare_robot.config),
        "--only",
        "learner",
        "--connect",
        bare_robot.endpoint,
        "--steps",
        "10",
        "--data",
        str(bare_robot.data),
        # Silero decodes step 2's 27 s of talk as fast as the CPU allows: at load 20 that took over the
        # test config's 2 s, and the talk was cut in two steps (15 s, then 9 s). The deadline is a bound:
        # a step still goes on once its readings are in
        "--set",
        "learner.deadlines.talk=10.0",
        timeout=60,
    )
    assert sum(line.startswith("step ") for line in result.stdout.splitlines()) == 10
    records = bare_robot.steps()
    assert_whole_log(records, 10)
    assert not any(r.degraded or r.missing_actuators for r in records)
    # after the 2 s the energy rule would calibrate on, step 1 hears [2, 5): the line's hiss; step 2 the
    # talk from 5 s to the end of the file (9 windows, tests/audio/test_vad.py); then silence
    assert [r.talk_seconds for r in records] == [0.0, 27.0] + [0.0] * 8
    audio_log = (tmp_path / "robot" / "logs" / "audio.log").read_text()
    assert "talk by Silero VAD" in audio_log and SILERO_VAD.describe() in audio_log
    assert robot_side.running()
    robot_side.signal(signal.SIGINT)
    wait_until(lambda: not robot_side.running(), 20, "the robot side to stop on SIGINT")
    assert robot_side.popen.returncode == 0
    # its session summary names the senses it ran: Silero VAD with its model's hash, the simulated others
    senses = json.loads((tmp_path / "robot" / "session-summary.json").read_text())["senses"]
    assert SILERO_VAD.describe() in senses["audio"] and senses["audio"].startswith(f"WAV file {conversation}")
    assert senses["range"] == senses["vision"] == "simulated: the simulated participant's responses"


@pytest.mark.netns
def test_learner_on_another_host_with_manami_run_learner_connect(bare_robot: TestRobot, two_hosts, tmp_path) -> None:
    router = f"tcp/{two_hosts.robot_ip}:{bare_robot.port}"
    robot_side = bare_robot.spawn(
        "up",
        "--only",
        "router,audio,range,vision,motion,voice,participant",
        "--insecure",  # the namespaces' own network, no one else on it
        "--listen",
        router,
        "--data",
        str(tmp_path / "robot"),
        name="robot-host",
        wrapper=two_hosts.run_in(two_hosts.robot),
    )
    for name in SERVICES:
        log = tmp_path / "robot" / "logs" / f"{name}.log"
        wait_until(
            lambda log=log, name=name: log.exists() and f"{name} up for robot" in log.read_text(),
            30,
            f"{name} on the robot host",
        )
    bare_robot.manami(
        "run",
        "learner",
        "--connect",
        router,
        "--set",
        "learner.steps=5",
        timeout=60,
        wrapper=two_hosts.run_in(two_hosts.pc),
    )
    records = bare_robot.steps()
    assert_whole_log(records, 5)
    assert not any(r.degraded or r.missing_actuators for r in records), records
    robot_side.stop()


def test_record_then_replay_gives_the_same_step_records(robot: TestRobot, tmp_path) -> None:
    recording = tmp_path / "session.mcap"
    recorder = robot.spawn("record", str(recording), name="record")
    wait_until(lambda: "recording" in recorder.log_text(), 20, "the recorder")
    robot.manami("up", "--config", str(robot.config), "--connect", robot.endpoint, "--steps", "8", timeout=60)
    logged = robot.steps()
    recorder.stop()
    from services.tools.replay import read_recording

    recorded = read_recording(str(recording))
    steps = [m for k, _, m in recorded if k == keys.step(robot.id)]
    assert steps == logged
    kinds = {type(m).__name__ for _, _, m in recorded}
    assert {
        "ActionCommand",
        "ActuatorDone",
        "SenseRequest",
        "TalkReading",
        "DistanceReading",
        "EmotionReading",
        "ParticipantResponse",
        "StepRecord",
    } <= kinds

    echo = robot.spawn("echo", "learner/step", "--count", "8", "--timeout", "30", name="echo")
    wait_until(lambda: "listening on" in echo.log_text(), 20, "echo to listen")
    robot.manami("replay", str(recording), "--speed", "0", "--key", "*/learner/step")
    out, _ = echo.popen.communicate(timeout=30)
    lines = out.decode().splitlines()
    assert len(lines) == 8
    echoed = [decode_json(line.split(" ", 1)[1], StepRecord) for line in lines]
    assert all(line.startswith(keys.step(robot.id) + " ") for line in lines)
    assert echoed == logged


def test_a_paced_participant_answers_after_talking_that_long(robot: TestRobot) -> None:
    from protocol.catalogue import load_catalogue
    from protocol.messages import ParticipantResponse
    from services.participant.person import SimulatedPerson

    action = load_catalogue().action("joke_owl")
    talk = SimulatedPerson(load_catalogue(), seed=4).respond(action.id).talk_seconds
    assert talk > 0
    robot.start("participant", participant__seed=4, participant__paced=True)
    echo = robot.spawn("echo", "participant/response", "--count", "1", "--timeout", "30", name="echo")
    wait_until(lambda: "listening on" in echo.log_text(), 20, "echo to listen")
    started = time.monotonic()
    robot.inject(f"""
        hold = 0.0
        [[message]]
        key = "learner/action"
        type = "action"
        step = 1
        category = 4
        action = {{ id = "{action.id}", category = "{action.category}", words = "{action.words}", motion = "{action.motion}" }}
        """)
    out, _ = echo.popen.communicate(timeout=30)
    elapsed = time.monotonic() - started
    response = decode_json(out.decode().split(" ", 1)[1], ParticipantResponse)
    assert response.talk_seconds == talk and response.step == 1
    assert talk <= elapsed < talk + 10


def test_two_robots_on_one_network_hear_only_their_own_messages(robot: TestRobot, tmp_path) -> None:
    fleet = {}
    for name in ("alpha", "beta"):
        fleet[name] = robot.spawn(
            "up",
            "--connect",
            robot.endpoint,
            "--steps",
            "10",
            "--data",
            str(tmp_path / name),
            "--set",
            f'robot="{name}"',
            name=f"up-{name}",
        )
    for name, launcher in fleet.items():
        wait_until(lambda launcher=launcher: not launcher.running(), 60, f"robot {name} to finish")
        assert launcher.popen.returncode == 0, launcher.log_text()
    from protocol.steplog import read_steps

    for name in fleet:
        records = list(read_steps(tmp_path / name / "steps-frac.jsonl"))
        assert_whole_log(records, 10)
        assert {r.robot for r in records} == {name}
        assert not any(r.degraded or r.missing_actuators for r in records)


def test_a_killed_learner_resumes_where_it_stopped(robot: TestRobot) -> None:
    for name in SERVICES:
        robot.start(name)
    # between steps the learner idles 0.2 s, so the kill lands there, not inside a step's file writes
    learner = robot.start("learner", learner__step_interval=0.2)
    wait_until(lambda: len(robot.steps()) >= 4, 30, "4 steps")
    learner.kill()
    killed_at = len(robot.steps())
    # the state is a checkpoint of at most a second ago: the log replays onto it, as the restart does
    verdict = verify_session(robot.data / "steps-frac.jsonl", robot.data / "learner-frac.json")
    assert verdict.ok and verdict.steps == killed_at, verdict.line()
    robot.start("learner", log_name="learner-again", learner__step_interval=0.2)
    wait_until(lambda: len(robot.steps()) >= killed_at + 3, 30, "3 steps after the restart")
    records = robot.steps()
    assert_whole_log(records, len(records))  # no step lost, none twice, S_t carried over the restart
    assert not any(r.degraded for r in records)


def test_the_tools_find_the_local_router_by_themselves(robot: TestRobot, tmp_path) -> None:
    """`manami status` as docs/robot.md shows it, with no --connect: it joins the router of this machine
    (router.listen, here the test robot's port), says so, and draws a table; with no router there it
    says where it looked."""
    robot.start("audio")
    result = robot.manami("status", "audio", "--set", "bus.connect=[]")
    assert f"manami status: joining the local router at {robot.endpoint} (no --connect given)" in result.stderr
    rows = [
        [cell.strip() for cell in re.split("[│┃]", line)[1:-1]]
        for line in result.stdout.splitlines()
        if re.match("[│┃]", line)
    ]
    assert rows[0] == ["service", "step", "received", "dropped", "stale", "failed", "dropped per key"]
    assert rows[1][0] == "audio" and rows[1][3:6] == ["0", "0", "0"] and rows[1][6] == "-"
    table = robot.manami("status", "audio", "range", "--set", "bus.connect=[]", check=False)
    # range was never started: no token, so "not running" (not a service that fails to answer)
    row = next(line for line in table.stdout.splitlines() if re.match(r"[│┃]\s*range\s", line))
    assert table.returncode == 1 and [c.strip() for c in re.split("[│┃]", row)[1:3]] == ["range", "not running"]
    assert "manami status: no answer from range" in table.stderr
    # --watch redraws the table until Ctrl-C (at a terminal, as rich sees FORCE_COLOR): three drawings, then SIGINT
    import subprocess
    import threading

    watch = subprocess.Popen(
        robot.argv("status", "audio", "--watch", "0.3", "--config", str(robot.config)),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**robot.env, "FORCE_COLOR": "1"},
    )
    guard = threading.Timer(60, watch.kill)  # a hung --watch fails the test instead of hanging it
    guard.start()
    try:
        drawn = 0
        while drawn < 3:
            line = watch.stdout.readline()
            assert line, "manami status --watch ended before drawing its table three times"
            drawn += f"robot {robot.id}" in line
        watch.send_signal(signal.SIGINT)
        _, errors = watch.communicate(timeout=30)
    finally:
        guard.cancel()
        if watch.poll() is None:  # it did not end: this test fails alone, with no process left to the next ones
            watch.kill()
            watch.communicate()
    assert watch.returncode == 0 and "Traceback" not in errors, errors
    from services.up.processes import free_port

    nobody = f"tcp/127.0.0.1:{free_port()}"
    refused = robot.manami(
        "echo", "learner/step", "--set", "bus.connect=[]", "--set", f'router.listen=["{nobody}"]', check=False
    )
    assert refused.returncode == 2
    assert refused.stderr.strip() == (
        f"manami echo: no --connect given and no router answers at {nobody} (this machine's, router.listen): "
        "start the robot (`manami up`) or give the router's endpoint with --connect ENDPOINT"
    )


def test_manami_up_drives_the_robot_with_discounted_ucb_and_refuses_a_changed_resume(bare_robot: TestRobot) -> None:
    """A baseline of the virtual study drives the robot: a whole log, a state the log replays to; a
    restart with another seed is refused naming it, and resumes with learner.resume=override."""
    up = ("up", "--config", str(bare_robot.config), "--listen", bare_robot.endpoint, "--algorithm", "ducb")
    result = bare_robot.manami(*up, "--steps", "12", timeout=120)
    assert len([line for line in result.stdout.splitlines() if line.startswith("step ")]) == 12, result.stdout
    records = bare_robot.steps("ducb")
    assert_whole_log(records, 12)
    assert {r.algorithm for r in records} == {"ducb"}
    saved = load_learner(bare_robot.data / "learner-ducb.json")
    fresh = make_learner("ducb", catalogue=saved.catalogue, params=saved.params, seed=saved.seed)
    assert replay(records, fresh).to_state() == saved.to_state()
    assert sum(saved.counts) > 0  # discounted counts: below 12, above 0

    refused = bare_robot.manami(*up, "--steps", "3", "--set", "learner.seed=5", timeout=120, check=False)
    assert refused.returncode != 0
    assert "learner.seed is 5 here, 0 in the checkpoint" in refused.stderr, refused.stderr
    assert len(bare_robot.steps("ducb")) == 12  # nothing was lost or added
    bare_robot.manami(*up, "--steps", "3", "--set", "learner.seed=5", "--set", "learner.resume=override", timeout=120)
    assert_whole_log(bare_robot.steps("ducb"), 15)
    assert load_learner(bare_robot.data / "learner-ducb.json").seed == 0  # the checkpoint's own
