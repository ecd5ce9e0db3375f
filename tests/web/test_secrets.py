"""No secret leaks: the console's token reaches the web service alone, through its environment, never
a command line (``ps`` shows every process's to every user); the logs print the console's address
without it; reports show the config with its secrets redacted.

In process: ``service_command`` (what ``manami up`` and the test fixtures start a service with),
``redacted``, the web service's console line. Then a real ``manami up --body browser``: the
``/proc/<pid>/cmdline`` and ``environ`` of each of its 8 services, its logs and its session summary.
"""

from __future__ import annotations

import json
from pathlib import Path

import msgspec
import pytest

from services.common.config import parse_value
from services.config import REDACTED, SECRET_FIELDS, load_config, redacted
from services.testing import wait_until
from services.up.processes import service_argv, service_command
from services.web.service import console_line

TOKEN = "5c0f" * 8


@pytest.mark.parametrize("service", ["web", "learner", "router", "audio"])
def test_a_secret_goes_to_its_own_services_environment_only_and_never_on_a_command_line(service: str) -> None:
    argv, env = service_command(service, "c.toml", {"web.token": TOKEN, "robot": "r1", "web.listen": "127.0.0.1:9"})
    assert TOKEN not in " ".join(argv)
    assert argv[-4:] == ["--set", 'robot="r1"', "--set", 'web.listen="127.0.0.1:9"']
    assert env == ({"MANAMI__WEB__TOKEN": f'"{TOKEN}"'} if service == "web" else {})
    if env:  # the service reads it back as the config's token (a TOML string, so digits stay text)
        assert load_config(environ=env).web.token == TOKEN
    assert parse_value(service_command("web", None, {"web.token": "12345"})[1]["MANAMI__WEB__TOKEN"]) == "12345"


def test_a_secret_on_a_command_line_is_refused() -> None:
    with pytest.raises(ValueError, match=r"^web.token is a secret: it reaches a service through its environment"):
        service_argv("web", None, {"web.token": TOKEN})


def test_the_config_in_a_report_has_its_secrets_redacted() -> None:
    assert SECRET_FIELDS == ("web.token",)
    shown = redacted(load_config(environ={"MANAMI__WEB__TOKEN": TOKEN}, overrides={"robot": "r7"}))
    assert shown["web"]["token"] == REDACTED and shown["robot"] == "r7" and TOKEN not in json.dumps(shown)
    plain = load_config(environ={})
    assert redacted(plain) == msgspec.to_builtins(plain)  # no token set: nothing to hide, shown as it is


@pytest.mark.parametrize(
    ("terminal", "configured", "line"),
    [
        (True, False, f"console: http://127.0.0.1:8080/console?token={TOKEN}"),
        (False, True, "console: http://127.0.0.1:8080/console?token=... (the token is not logged: web.token)"),
        (
            False,
            False,
            "console: http://127.0.0.1:8080/console?token=... (the token is not logged: a new token, shown on a"
            " terminal only: set web.token to know it)",
        ),
    ],
)
def test_the_web_service_prints_the_consoles_token_to_a_terminal_only(terminal, configured, line) -> None:
    assert console_line("http://127.0.0.1:8080/console", TOKEN, configured, terminal) == line


def children(pid: int) -> list[int]:
    """The child processes of ``pid`` (the kernel's list of each of its threads)."""
    found: list[int] = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        found += [int(child) for child in (task / "children").read_text().split()]
    return found


def proc_text(pid: int, name: str) -> str:
    return Path(f"/proc/{pid}/{name}").read_bytes().replace(b"\0", b" ").decode(errors="replace")


@pytest.mark.process
@pytest.mark.slow
def test_manami_up_puts_the_token_on_no_command_line_and_in_no_log_or_summary(body_factory) -> None:
    body = body_factory()
    token = body.console.split("?token=", 1)[1]
    assert len(token) == 32
    services = ("router", "audio", "range", "vision", "motion", "voice", "web", "learner")

    def running() -> dict[str, int] | None:
        found = {proc_text(pid, "cmdline").split(" run ", 1)[-1].split()[0]: pid for pid in children(body.process.pid)}
        up = all(name == "router" or " up for robot " in body.log(name) for name in services)
        return found if sorted(found) == sorted(services) and up else None

    pids = wait_until(running, 60, "the 8 services of manami up to be up")
    for name, pid in pids.items():
        assert token not in proc_text(pid, "cmdline"), name
        environ = proc_text(pid, "environ")
        assert (token in environ) is (name == "web"), name  # the web service's alone, MANAMI__WEB__TOKEN
    assert token not in proc_text(body.process.pid, "cmdline")
    assert f'MANAMI__WEB__TOKEN="{token}"' in proc_text(pids["web"], "environ")
    web_log = body.log("web")
    assert (
        f"console: http://127.0.0.1:{body.web_port}/console?token=... (the token is not logged: web.token)" in web_log
    )
    assert body.stop() == 0
    # manami up told its own terminal the whole address, once; no file it leaves holds the token
    assert [line for line in body.lines if token in line] == [f"console: {body.console}"]
    files = [p for p in body.data.rglob("*") if p.is_file()]
    assert any(p.name == "session-summary.json" for p in files) and any(p.name == "web.log" for p in files)
    assert [p for p in files if token.encode() in p.read_bytes()] == []


def test_a_secret_given_with_set_is_taken_with_a_warning_naming_the_safer_ways(capsys) -> None:
    import argparse

    from services.config import overrides_from_args

    assert overrides_from_args(argparse.Namespace(set=[f"web.token={TOKEN}", "robot=r1"])) == {
        "web.token": TOKEN,
        "robot": "r1",
    }
    assert capsys.readouterr().err == (
        "manami: warning: --set web.token puts a secret on this command line, which ps shows to every user of this"
        " machine; set it in a config file only you can read (0600) or in $MANAMI__WEB__TOKEN\n"
    )
