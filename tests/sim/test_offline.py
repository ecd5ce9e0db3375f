"""The offline session and ``manami sim``: a whole log, one printed line a step, a resumable state."""

import json
import subprocess
import sys

import pytest

from protocol.steplog import read_steps
from services.learner.algorithms import ALGORITHMS
from services.learner.persistence import load_learner
from services.learner.scoring import reward_for, state_from_score, total_score
from services.sim import run_offline_session

FIELDS = {
    "step",
    "state",
    "category",
    "action",
    "talk_seconds",
    "distance_cm",
    "emotion",
    "score",
    "next_state",
    "reward",
    "forgot",
    "degraded",
    "time",
}


@pytest.mark.parametrize("algorithm", ["frac", "q"])
def test_session_log_is_whole_and_consistent(tmp_path, algorithm):
    lines = []
    summary = run_offline_session(algorithm, steps=120, seed=3, data_dir=tmp_path, on_step=lines.append)
    assert summary.steps == 120 and len(lines) == 120
    raw = [json.loads(line) for line in (tmp_path / f"steps-{algorithm}.jsonl").read_text().splitlines()]
    assert FIELDS <= raw[0].keys()
    records = list(read_steps(tmp_path / f"steps-{algorithm}.jsonl"))
    assert [r.step for r in records] == list(range(1, 121))
    for before, after in zip(records, records[1:]):
        assert after.state == before.next_state  # S_t inherits S_{t+1}
    assert records[0].state == 1
    for r in records:
        assert r.score == total_score(r.talk_seconds, r.distance_cm, r.emotion)
        assert r.next_state == state_from_score(r.score)
        assert r.reward == reward_for(r.next_state)
        assert not r.degraded
    learner = load_learner(tmp_path / f"learner-{algorithm}.json")
    assert learner.step == 120 and learner.state == records[-1].next_state


def test_session_resumes_from_its_folder(tmp_path):
    run_offline_session("frac", steps=10, seed=1, data_dir=tmp_path)
    run_offline_session("frac", steps=5, seed=1, data_dir=tmp_path)
    steps = [r.step for r in read_steps(tmp_path / "steps-frac.jsonl")]
    assert steps == list(range(1, 16))


def test_forgetting_shows_in_the_log(tmp_path):
    from services.participant.settings import PersonParams

    grumpy = PersonParams(preferences=(0.0,) * 5, noise=0.0)  # never pleased: every step a penalty
    run_offline_session("frac", steps=25, seed=0, data_dir=tmp_path, person=grumpy)
    forgot = [r.step for r in read_steps(tmp_path / "steps-frac.jsonl") if r.forgot]
    assert forgot == [10, 20]


@pytest.mark.process
def test_manami_sim_prints_one_line_a_step(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "services.cli", "sim", "--steps", "7", "--data", str(tmp_path), "--algorithm", "q"],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    out = result.stdout.splitlines()
    assert [line.split()[:2] for line in out[:7]] == [["step", str(i)] for i in range(1, 8)]
    assert out[7].startswith("q: 7 steps")


@pytest.mark.process
def test_manami_sim_names_a_bad_argument(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "services.cli", "sim", "--steps", "-1", "--data", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2 and "steps (-1)" in result.stderr


@pytest.mark.parametrize("algorithm", [name for name in ALGORITHMS if name not in ("frac", "q")])
def test_every_baseline_runs_a_whole_session_and_resumes(tmp_path, algorithm):
    run_offline_session(algorithm, steps=40, seed=3, data_dir=tmp_path)
    run_offline_session(algorithm, steps=20, seed=3, data_dir=tmp_path)
    records = list(read_steps(tmp_path / f"steps-{algorithm}.jsonl"))
    assert [r.step for r in records] == list(range(1, 61)) and {r.algorithm for r in records} == {algorithm}
    assert all(after.state == before.next_state for before, after in zip(records, records[1:]))
    assert load_learner(tmp_path / f"learner-{algorithm}.json").step == 60


@pytest.mark.process
def test_manami_sim_compares_two_algorithms_and_lists_the_registry(tmp_path):
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "services.cli",
            "sim",
            "--steps",
            "5",
            "--data",
            str(tmp_path),
            "--quiet",
            "--algorithm",
            "ducb,frac",
        ],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    out = result.stdout.splitlines()
    assert [line.split(":")[0] for line in out] == ["ducb", "frac"]
    assert len(list(read_steps(tmp_path / "steps-ducb.jsonl"))) == 5
    bad = subprocess.run(
        [sys.executable, "-m", "services.cli", "sim", "--algorithm", "frac,sarsa"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert bad.returncode == 2
    assert "'sarsa' is unknown; expected one of frac, q, random, egreedy, ducb, recovering" in bad.stderr
    helped = subprocess.run(
        [sys.executable, "-m", "services.cli", "sim", "--help"], capture_output=True, text=True, timeout=60, check=True
    )
    assert "ducb: discounted UCB" in " ".join(helped.stdout.split())
