"""`manami verify DATA`: a session's log against its saved state, one line, the first step that differs."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from services.sim import run_offline_session

pytestmark = pytest.mark.process


def verify(folder: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "services.cli", "verify", str(folder)], capture_output=True, text=True, timeout=60
    )


def rewrite_line(log: Path, step: int, **changes: object) -> None:
    lines = log.read_text().splitlines()
    record = json.loads(lines[step - 1])
    record.update(changes)
    lines[step - 1] = json.dumps(record)
    log.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("algorithm", ["frac", "q"])
def test_a_whole_session_belongs_together(tmp_path: Path, algorithm: str) -> None:
    run_offline_session(algorithm, steps=40, seed=5, data_dir=tmp_path)
    result = verify(tmp_path)
    assert result.returncode == 0, result.stderr
    assert result.stdout == (
        f"{tmp_path}: steps-{algorithm}.jsonl (40 steps) and learner-{algorithm}.json belong "
        "together: the log replays exactly to the saved state (step 40)\n"
    )


def other_action(log: Path, step: int) -> str:
    logged = json.loads(log.read_text().splitlines()[step - 1])["action"]
    return "joke_owl" if logged != "joke_owl" else "joke_fish"


@pytest.mark.parametrize(
    ("doctor", "expected"),
    [
        (lambda log: rewrite_line(log, 12, action=other_action(log, 12)), "the first step that differs: step 12: "),
        (
            lambda log: rewrite_line(log, 7, reward=99.0),
            "the first step that differs: step 7: replayed, the learner's rules give reward ",
        ),
        (
            lambda log: log.write_text("".join(log.read_text().splitlines(keepends=True)[:30])),
            "the saved state is at step 40 but the log ends at step 30: the log is missing steps",
        ),
    ],
    ids=["another action", "another reward", "steps missing"],
)
def test_a_doctored_log_names_the_first_step_that_differs(tmp_path: Path, doctor, expected: str) -> None:
    run_offline_session("frac", steps=40, seed=5, data_dir=tmp_path)
    doctor(tmp_path / "steps-frac.jsonl")
    result = verify(tmp_path)
    assert result.returncode == 1
    (line,) = result.stdout.splitlines()
    assert line.startswith(f"{tmp_path}: steps-frac.jsonl (") and " do not belong together: " in line
    assert expected in line


def test_the_state_of_another_session_does_not_belong(tmp_path: Path) -> None:
    run_offline_session("frac", steps=40, seed=5, data_dir=tmp_path / "a")
    run_offline_session("frac", steps=40, seed=6, data_dir=tmp_path / "b")
    shutil.copy(tmp_path / "b" / "learner-frac.json", tmp_path / "a" / "learner-frac.json")
    result = verify(tmp_path / "a")
    assert result.returncode == 1 and "the first step that differs: step 1: " in result.stdout


def test_a_log_ahead_of_its_state_belongs_and_says_so(tmp_path: Path) -> None:
    """A run that saves sparsely and is killed: the log goes on past the saved state."""
    run_offline_session("frac", steps=20, seed=5, data_dir=tmp_path)
    earlier = (tmp_path / "learner-frac.json").read_bytes()
    run_offline_session("frac", steps=10, seed=5, data_dir=tmp_path)  # resumes: steps 21-30
    (tmp_path / "learner-frac.json").write_bytes(earlier)
    result = verify(tmp_path)
    assert result.returncode == 0
    assert "belong together: the log replays to the saved state (step 20) and goes on to step 30" in result.stdout


def test_a_folder_without_a_session_is_refused(tmp_path: Path) -> None:
    result = verify(tmp_path)
    assert result.returncode == 2
    assert result.stderr.strip() == (
        f"manami verify: {tmp_path}: no learner state (learner-<algorithm>.json) with its step log to verify"
    )
