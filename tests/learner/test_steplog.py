"""The step log: whole JSON lines, flushed each step; a torn last line is cut, not parsed."""

import json

import pytest

from protocol.messages import Emotion, StepRecord
from protocol.steplog import StepLogError, read_steps
from services.learner.steplog import StepLog


def record(step):
    return StepRecord(
        robot="manami",
        algorithm="frac",
        step=step,
        state=1,
        category=2,
        action="ask_hobby",
        talk_seconds=9.0,
        distance_cm=35.0,
        emotion=Emotion.HAPPY,
        score=5.0,
        next_state=3,
        reward=10.0,
        forgot=False,
        degraded=False,
        time=1700000000.0 + step,
    )


def test_each_append_is_on_disk_at_once(tmp_path):
    path = tmp_path / "steps.jsonl"
    with StepLog(path) as log:
        for step in (1, 2, 3):
            log.append(record(step))
            lines = path.read_bytes().splitlines()  # read by another handle, before close
            assert len(lines) == step
            assert json.loads(lines[-1])["step"] == step
    assert [r.step for r in read_steps(path)] == [1, 2, 3]


@pytest.mark.parametrize("torn", [b'{"type":"step","robot":"man', b"{", b'{"type":"step"' * 1000])
def test_torn_last_line_is_cut_on_open(tmp_path, torn):
    path = tmp_path / "steps.jsonl"
    with StepLog(path) as log:
        log.append(record(1))
        log.append(record(2))
    whole = path.read_bytes()
    path.write_bytes(whole + torn)
    with pytest.raises(StepLogError, match="torn last line"):
        list(read_steps(path))
    with StepLog(path) as log:
        assert log.repaired_bytes == len(torn)
        assert log.last_step() == 2
        log.append(record(3))
    assert [r.step for r in read_steps(path)] == [1, 2, 3]


def test_only_line_torn(tmp_path):
    path = tmp_path / "steps.jsonl"
    path.write_bytes(b'{"type":"st')
    with StepLog(path) as log:
        assert log.last_step() == 0
    assert path.read_bytes() == b""


def test_a_bad_whole_line_is_an_error_naming_the_line(tmp_path):
    path = tmp_path / "steps.jsonl"
    with StepLog(path) as log:
        log.append(record(1))
    with path.open("ab") as handle:
        handle.write(b'{"type":"step","step":"two"}\n')
    with pytest.raises(StepLogError, match=r"steps.jsonl:2: not a step record"):
        list(read_steps(path))
