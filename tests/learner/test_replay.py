"""Replaying a log reproduces the saved learner; a doctored log is caught at its step."""

import subprocess
import sys
import time

import msgspec
import numpy as np
import pytest

from services.learner.algorithms import ALGORITHMS, FracQLearning, QLearning, make_learner
from services.learner.persistence import load_learner
from services.learner.replay import ReplayMismatch, replay
from protocol.steplog import read_steps
from services.sim import run_offline_session


@pytest.mark.parametrize("kind", [FracQLearning, QLearning], ids=["frac", "q"])
def test_replay_reaches_the_saved_state(tmp_path, kind):
    run_offline_session(kind.algorithm, steps=150, seed=21, data_dir=tmp_path)
    saved = load_learner(tmp_path / f"learner-{kind.algorithm}.json")
    again = replay(read_steps(tmp_path / f"steps-{kind.algorithm}.jsonl"), kind(seed=21))
    np.testing.assert_array_equal(again.q, saved.q)
    assert (again.tau, again.penalty_count, again.state, again.step) == (
        saved.tau,
        saved.penalty_count,
        saved.state,
        saved.step,
    )
    assert again.rng.getstate() == saved.rng.getstate()


@pytest.mark.parametrize("algorithm", list(ALGORITHMS))
def test_every_algorithms_log_replays_to_its_saved_state(tmp_path, algorithm):
    run_offline_session(algorithm, steps=150, seed=21, data_dir=tmp_path)
    saved = load_learner(tmp_path / f"learner-{algorithm}.json")
    again = replay(read_steps(tmp_path / f"steps-{algorithm}.jsonl"), make_learner(algorithm, seed=21))
    assert again.to_state() == saved.to_state() and again.step == 150


@pytest.mark.parametrize(
    ("doctor", "message"),
    [
        (lambda rs: rs[:5] + rs[6:], "step 7 follows step 5"),
        (lambda rs: rs[:5] + [rs[4]] + rs[5:], "step 5 follows step 5"),
        (lambda rs: rs[:3] + [msgspec.structs.replace(rs[3], reward=rs[3].reward + 1)] + rs[4:], "step 4: replayed"),
    ],
    ids=["lost", "twice", "altered"],
)
def test_doctored_log_is_caught(tmp_path, doctor, message):
    run_offline_session("frac", steps=12, seed=2, data_dir=tmp_path)
    records = list(read_steps(tmp_path / "steps-frac.jsonl"))
    with pytest.raises(ReplayMismatch, match=message):
        replay(doctor(records), FracQLearning(seed=2))


def test_steps_an_actuator_missed_replay_as_logged(tmp_path):
    """An action motion or voice did not perform is recorded, not scored: it replays as logged."""
    run_offline_session("frac", steps=12, seed=2, data_dir=tmp_path)
    records = list(read_steps(tmp_path / "steps-frac.jsonl"))
    records[3] = msgspec.structs.replace(records[3], missing_actuators=("motion",))
    records[7] = msgspec.structs.replace(records[7], missing_actuators=("motion", "voice"))
    again = replay(records, FracQLearning(seed=2))
    np.testing.assert_array_equal(again.q, load_learner(tmp_path / "learner-frac.json").q)


@pytest.mark.slow
@pytest.mark.parametrize("every", ["1", "0"], ids=["saved-every-step", "saved-at-the-end"])
@pytest.mark.process
def test_sigkill_at_any_moment_loses_and_repeats_nothing(tmp_path, every):
    """Real process, real SIGKILL at spread-out moments, restarted each time on the same folder.

    Saved at the end only, each restart replays the logged steps onto the last saved state."""
    command = [
        sys.executable,
        "-m",
        "services.cli",
        "sim",
        "--algorithm",
        "frac",
        "--seed",
        "5",
        "--quiet",
        "--durable",
        "--checkpoint-every",
        every,
        "--steps",
        "100000",
        "--data",
        str(tmp_path),
    ]
    for delay in (0.35, 0.5, 0.42, 0.61, 0.38, 0.55):
        process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            time.sleep(delay)
        finally:
            process.kill()
            process.wait(timeout=10)
    subprocess.run(
        command[:-4] + ["--steps", "5", "--data", str(tmp_path)], check=True, timeout=60, capture_output=True
    )
    records = list(read_steps(tmp_path / "steps-frac.jsonl"))
    assert records and [r.step for r in records] == list(range(1, len(records) + 1))
    saved = load_learner(tmp_path / "learner-frac.json")
    assert saved.step == len(records)
    again = replay(records, FracQLearning(seed=5))
    np.testing.assert_array_equal(again.q, saved.q)
    assert again.rng.getstate() == saved.rng.getstate() and again.tau == saved.tau
