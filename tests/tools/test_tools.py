"""The inject script format, the launcher's command lines and the status tables (the tools run for
real in test_processes)."""

from __future__ import annotations

import io
import re

import pytest
from rich.console import Console

from protocol.codec import decode_checked
from protocol.messages import MAX_NOTE, ControlCommand, DistanceReading, TalkReading
from services.common.config import parse_value
from services.tools.inject import ScriptError, parse_script
from services.tools.status import RobotRow, robots_table, status_table
from services.up.processes import connect_endpoint, service_argv, toml_value

SCRIPT = """
alive = ["audio"]
hold = 0.5

[[message]]
at = 0.2
key = "range/distance"
type = "distance"
step = 2
cm = 40

[[message]]
key = "audio/talk"
type = "talk"
step = 1
seconds = 6

[[message]]
at = 0.1
key = "manami/other/audio/talk"
raw_hex = "c1ff"
"""


def test_a_script_is_typed_robot_filled_and_time_ordered() -> None:
    script = parse_script(SCRIPT, robot="r1")
    assert script.alive == ("audio",) and script.hold == 0.5
    assert [(e.at, e.key) for e in script.entries] == [
        (0.0, "manami/r1/audio/talk"),
        (0.1, "manami/other/audio/talk"),
        (0.2, "manami/r1/range/distance"),
    ]
    assert decode_checked(script.entries[0].payload, TalkReading) == TalkReading(robot="r1", step=1, seconds=6.0)
    assert decode_checked(script.entries[2].payload, DistanceReading).cm == 40.0
    assert script.entries[1].payload == b"\xc1\xff"


def test_a_script_sends_operator_controls_on_the_control_key() -> None:
    text = '[[message]]\nkey = "control/command"\ntype = "control"\ncommand = "marker"\nnote = "tea"\ntime = 5.5\n'
    (entry,) = parse_script(text, robot="r1").entries
    assert entry.key == "manami/r1/control/command"
    assert decode_checked(entry.payload, ControlCommand) == ControlCommand(
        robot="r1", command="marker", note="tea", time=5.5
    )


@pytest.mark.parametrize(
    ("text", "named"),
    [
        (
            '[[message]]\nkey = "range/distance"\ntype = "distance"\nstep = 1\ncm = -4\n',
            "message[0]: Expected `float` >= 0.0",
        ),
        (
            '[[message]]\nkey = "vision/emotion"\ntype = "emotion"\nstep = 1\nemotion = "bored"\n',
            "message[0]: Invalid enum value 'bored'",
        ),
        ('[[message]]\ntype = "talk"\nstep = 1\n', "message[0]: key: missing"),
        ('[[message]]\nkey = "a"\ntype = "teleport"\n', "message[0]: Invalid value 'teleport'"),
        ('alive = ["kitchen"]\n', "alive:"),
        ("hold = -1\n", "hold:"),
        ("speed = 3\n", "unknown top-level fields ['speed']"),
        (
            '[[message]]\nkey = "control/command"\ntype = "control"\ncommand = "dance"\n',
            "message[0]: Invalid enum value 'dance'",
        ),
        (
            f'[[message]]\nkey = "control/command"\ntype = "control"\ncommand = "marker"\nnote = "{"x" * (MAX_NOTE + 1)}"\n',
            f"message[0]: Expected `str` of length <= {MAX_NOTE}",
        ),
    ],
)
def test_a_bad_script_names_the_entry_and_the_fault(text, named) -> None:
    with pytest.raises(ScriptError) as error:
        parse_script(text, robot="r1", source="s.toml")
    assert str(error.value).startswith("s.toml: ") and named in str(error.value)


@pytest.mark.parametrize("value", [5, 2.5, True, "tcp/127.0.0.1:7447", ["audio", "range"], []])
def test_overrides_pass_to_children_as_toml_values(value) -> None:
    assert parse_value(toml_value(value)) == value


def test_service_command_line_and_endpoints() -> None:
    argv = service_argv("range", "c.toml", {"bus.connect": ["tcp/127.0.0.1:9"]})
    assert argv[1:] == [
        "-m",
        "services.cli",
        "run",
        "range",
        "--config",
        "c.toml",
        "--set",
        'bus.connect=["tcp/127.0.0.1:9"]',
    ]
    assert connect_endpoint("tcp/0.0.0.0:7447") == "tcp/127.0.0.1:7447"
    with pytest.raises(ValueError, match="tcp/HOST:PORT"):
        connect_endpoint("udp/1.2.3.4")


def test_a_router_endpoint_already_in_use_is_refused_before_starting() -> None:
    import socket

    from services.up.processes import ensure_free

    with socket.socket() as listener:
        listener.bind(("127.0.0.1", 0))
        listener.listen()
        endpoint = f"tcp/127.0.0.1:{listener.getsockname()[1]}"
        with pytest.raises(RuntimeError, match="cannot listen on .*--listen"):
            ensure_free(endpoint)
    ensure_free(endpoint)


def table_rows(table: object) -> list[list[str]]:
    """The cells of a rich table as drawn, a list a line (the header first)."""
    console = Console(file=io.StringIO(), width=160, color_system=None)
    console.print(table)
    drawn = console.file.getvalue()  # type: ignore[attr-defined]
    return [
        [cell.strip() for cell in re.split("[│┃]", line)[1:-1]] for line in drawn.splitlines() if re.match("[│┃]", line)
    ]


def test_status_all_draws_a_row_a_robot_naming_the_services_it_misses() -> None:
    everything = ("audio", "learner", "motion", "participant", "range", "vision", "voice")
    rows = [
        RobotRow(robot="r1", alive=everything, step=12, algorithm="frac", degraded=2, restarts=1),
        RobotRow(robot="r2", alive=("audio", "range"), dropped=3),
    ]
    table = robots_table(rows)
    assert table.title == "2 robots on the network"
    assert table_rows(table) == [
        ["robot", "step", "algorithm", "degraded", "restarts", "dropped", "missing"],
        ["r1", "12", "frac", "2", "1", "0", "-"],
        ["r2", "-", "", "", "", "3", "vision, motion, voice, learner"],
    ]
    assert robots_table(rows[:1]).title == "1 robot on the network"


def test_a_service_without_an_answer_is_not_running_when_it_has_no_token() -> None:
    """`manami status` with the simulated body lists web too: with no web token it is "not running";
    a service whose token is up but that does not answer is "no answer"."""
    console = Console(file=io.StringIO(), width=120)
    console.print(status_table({}, "manami", ["audio", "web"], running={"audio"}))
    rows = {
        cells[0]: cells[1]
        for line in console.file.getvalue().splitlines()
        if re.match("[│┃]", line) and (cells := [c.strip() for c in re.split("[│┃]", line)[1:-1]])
    }
    assert rows["audio"] == "no answer" and rows["web"] == "not running"
