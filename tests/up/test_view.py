"""What `manami up` shows: a line a step at a human pace, one live line when faster, the summary;
all read from the step log (a log another process is appending to, torn lines and all)."""

from __future__ import annotations

import io
import re
from pathlib import Path

import pytest
from rich.console import Console

from protocol.catalogue import load_catalogue
from protocol.codec import encode_json
from protocol.messages import StepRecord
from protocol.steplog import StepTail
from services.up.command import banner
from services.up.view import READABLE_RATE, RATE_WINDOW, SessionSummary, StepView

CATEGORIES = load_catalogue().categories


def record(
    step: int,
    time: float,
    reward: float = 5.0,
    forgot: bool = False,
    degraded: tuple[str, ...] = (),
    missing: tuple[str, ...] = (),
) -> StepRecord:
    return StepRecord(
        robot="r1",
        algorithm="frac",
        step=step,
        state=1,
        category=4,
        action="joke_owl",
        talk_seconds=6.0,
        distance_cm=50.0,
        emotion="happy",
        score=1.0,
        next_state=2,
        reward=reward,
        forgot=forgot,
        degraded=bool(degraded),
        time=time,
        degraded_sensors=degraded,
        missing_actuators=missing,
    )


def test_the_summary_counts_this_runs_steps_once() -> None:
    summary = SessionSummary(resumed_at=2)
    records = [
        record(1, 0, reward=100),
        record(2, 1, reward=100),  # before the resume: not this run's
        record(3, 2, reward=10, forgot=True),
        record(4, 3, reward=-5, degraded=("talk", "emotion")),
        record(5, 4, reward=5, degraded=("talk",), missing=("voice",)),
        record(6, 5, reward=0),
    ]
    counted = [summary.add(r) for r in [*records, records[3]]]  # step 4 again: a log read twice
    assert counted == [False, False, True, True, True, True, False]
    assert (summary.steps, summary.first, summary.last, summary.forgot) == (4, 3, 6, 1)
    assert summary.mean_reward == pytest.approx((10 - 5 + 5 + 0) / 4)  # 2.5
    lines = summary.lines(
        Path("data/demo"), Path("data/demo/steps-frac.jsonl"), {"audio": 2, "learner": 1}, "stopped (Ctrl-C or SIGTERM)"
    )
    assert lines == [
        "manami up: stopped (Ctrl-C or SIGTERM): 4 steps this run (steps 3-6), mean reward +2.50, 1 forgetting events"
        " (resumed after step 2)",
        "  degraded steps: 2 (emotion 1, talk 2)",
        "  actions not done: voice 1",
        "  restarts: audio 2, learner 1",
        "  data: data/demo (step log steps-frac.jsonl, service logs in data/demo/logs)",
    ]


def test_no_step_is_said_so() -> None:
    assert SessionSummary().lines(Path("d"), Path("d/steps-q.jsonl"), {}, "finished")[0] == (
        "manami up: finished: no step this run"
    )


def view(terminal: bool) -> tuple[StepView, io.StringIO]:
    out = io.StringIO()
    console = Console(file=out, force_terminal=terminal, width=200, color_system=None)
    return StepView(console, CATEGORIES, SessionSummary()), out


@pytest.mark.parametrize("terminal", [True, False])
def test_human_paced_steps_get_a_line_each(terminal: bool) -> None:
    shown, out = view(terminal)
    shown.show(record(n, 2.0 * n) for n in range(1, 11))  # a step every 2 s
    shown.close()
    lines = out.getvalue().splitlines()
    assert [line.split()[1] for line in lines] == [str(n) for n in range(1, 11)]
    assert all("jokes/joke_owl" in line for line in lines)


def test_fast_steps_at_a_terminal_become_one_live_status_line() -> None:
    shown, out = view(terminal=True)
    interval = 0.5 / READABLE_RATE  # twice as fast as readable
    for n in range(1, 41):
        shown.show([record(n, n * interval, degraded=("talk",) if n % 10 == 0 else ())])
    shown.close()
    text = out.getvalue()
    step_lines = [line for line in text.splitlines() if line.startswith("step ") and "S=" in line]
    # the first steps come before the rate is known; from then on, no step lines
    assert len(step_lines) == RATE_WINDOW - 1
    assert "one status line from here" in text
    drawn = re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "\n", text.replace("\r", "\n"))  # cursor moves: rich Live
    last = [line for line in drawn.splitlines() if line.strip()][-1]
    assert "step 40" in last and "4 steps/s" in last and "degraded 4" in last and "mean reward +5.00" in last


def test_fast_steps_into_a_pipe_keep_every_line() -> None:
    shown, out = view(terminal=False)
    shown.show(record(n, n * 0.001) for n in range(1, 101))
    shown.close()
    assert len(out.getvalue().splitlines()) == 100


def test_the_tail_gives_whole_new_records_and_rereads_a_rewritten_log(tmp_path: Path) -> None:
    log = tmp_path / "steps-frac.jsonl"
    tail = StepTail(log)
    assert tail.read() == []  # no log yet
    first, second, third = (record(n, n) for n in (1, 2, 3))
    line = encode_json(second) + b"\n"
    log.write_bytes(encode_json(first) + b"\n" + line[:20])  # a line being written
    assert tail.read() == [first]
    with log.open("ab") as handle:
        handle.write(line[20:])
    assert tail.read() == [second]
    log.write_bytes(encode_json(third) + b"\n")  # shorter: rewritten (a log mended at open)
    assert tail.read() == [third]


@pytest.mark.parametrize(
    ("services", "listen", "connect", "where"),
    [
        (
            ["router", "audio", "learner"],
            "tcp/0.0.0.0:7447",
            "tcp/127.0.0.1:7447",
            "the router listening on tcp/0.0.0.0:7447",
        ),
        (["learner"], "tcp/0.0.0.0:7447", "tcp/10.0.0.5:7447", "the router at tcp/10.0.0.5:7447"),
    ],
)
def test_the_banner_says_where_the_router_listens_not_where_up_dials_it(services, listen, connect, where) -> None:
    line = banner(services, "manami", listen, connect, Path("data/demo/logs"))
    assert line == f"manami up: {', '.join(services)} for robot manami, {where}; logs in data/demo/logs"
