"""No secret leaks: the console's token and the avatar page's reach the web service alone, through its
environment, never a command line (``ps`` shows every process's to every user); the logs print the
pages' addresses without them; reports show the config with its secrets redacted.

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
from services.web.service import address_line

TOKEN = "5c0f" * 8
AVATAR_TOKEN = "a7a7" * 8


@pytest.mark.parametrize("service", ["web", "learner", "router", "audio"])
def test_a_secret_goes_to_its_own_services_environment_only_and_never_on_a_command_line(service: str) -> None:
    overrides = {"web.token": TOKEN, "robot": "r1", "web.avatar_token": AVATAR_TOKEN, "web.listen": "127.0.0.1:9"}
    argv, env = service_command(service, "c.toml", overrides)
    assert TOKEN not in " ".join(argv) and AVATAR_TOKEN not in " ".join(argv)
    assert argv[-4:] == ["--set", 'robot="r1"', "--set", 'web.listen="127.0.0.1:9"']
    secrets = {"MANAMI__WEB__TOKEN": f'"{TOKEN}"', "MANAMI__WEB__AVATAR_TOKEN": f'"{AVATAR_TOKEN}"'}
    assert env == (secrets if service == "web" else {})
    if env:  # the service reads them back as the config's tokens (TOML strings, so digits stay text)
        web = load_config(environ=env).web
        assert (web.token, web.avatar_token) == (TOKEN, AVATAR_TOKEN)
    assert parse_value(service_command("web", None, {"web.token": "12345"})[1]["MANAMI__WEB__TOKEN"]) == "12345"


def test_a_secret_on_a_command_line_is_refused() -> None:
    with pytest.raises(ValueError, match=r"^web.token is a secret: it reaches a service through its environment"):
        service_argv("web", None, {"web.token": TOKEN})


def test_the_config_in_a_report_has_its_secrets_redacted() -> None:
    assert SECRET_FIELDS == ("web.token", "web.avatar_token")
    environ = {"MANAMI__WEB__TOKEN": TOKEN, "MANAMI__WEB__AVATAR_TOKEN": AVATAR_TOKEN}
    shown = redacted(load_config(environ=environ, overrides={"robot": "r7"}))
    assert shown["web"]["token"] == shown["web"]["avatar_token"] == REDACTED and shown["robot"] == "r7"
    assert TOKEN not in json.dumps(shown) and AVATAR_TOKEN not in json.dumps(shown)
    plain = load_config(environ={})
    assert redacted(plain) == msgspec.to_builtins(plain)  # no token set: nothing to hide, shown as it is


@pytest.mark.parametrize(
    ("page", "address", "field"),
    [
        ("console", "http://127.0.0.1:8080/console", "web.token"),
        ("avatar", "http://127.0.0.1:8080/", "web.avatar_token"),
    ],
)
@pytest.mark.parametrize(
    ("terminal", "configured", "line"),
    [
        (True, False, "{page}: {address}?token=" + TOKEN),
        (False, True, "{page}: {address}?token=... (the token is not logged: {field})"),
        (
            False,
            False,
            "{page}: {address}?token=... (the token is not logged: a new token, shown on a terminal only: set"
            " {field} to know it)",
        ),
    ],
)
def test_the_web_service_prints_each_pages_token_to_a_terminal_only(
    page, address, field, terminal, configured, line
) -> None:
    shown = line.format(page=page, address=address, field=field)
    assert address_line(page, address, TOKEN, field, configured, terminal) == shown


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
    token, avatar_token = body.console.split("?token=", 1)[1], body.avatar.split("?token=", 1)[1]
    assert len(token) == len(avatar_token) == 32 and token != avatar_token
    services = ("router", "audio", "range", "vision", "motion", "voice", "web", "learner")

    def running() -> dict[str, int] | None:
        found = {proc_text(pid, "cmdline").split(" run ", 1)[-1].split()[0]: pid for pid in children(body.process.pid)}
        up = all(name == "router" or " up for robot " in body.log(name) for name in services)
        return found if sorted(found) == sorted(services) and up else None

    pids = wait_until(running, 60, "the 8 services of manami up to be up")
    for secret in (token, avatar_token):
        for name, pid in pids.items():
            assert secret not in proc_text(pid, "cmdline"), name
            environ = proc_text(pid, "environ")
            assert (secret in environ) is (name == "web"), name  # the web service's alone
        assert secret not in proc_text(body.process.pid, "cmdline")
    web_environ = proc_text(pids["web"], "environ")
    assert f'MANAMI__WEB__TOKEN="{token}"' in web_environ
    assert f'MANAMI__WEB__AVATAR_TOKEN="{avatar_token}"' in web_environ
    web_log = body.log("web")
    base = f"http://127.0.0.1:{body.web_port}"
    assert f"avatar: {base}/?token=... (the token is not logged: web.avatar_token)" in web_log
    assert f"console: {base}/console?token=... (the token is not logged: web.token)" in web_log
    assert body.stop() == 0
    # manami up told its own terminal each whole address, once; no file it leaves holds a token
    assert [line for line in body.lines if token in line] == [f"console: {body.console}"]
    assert [line for line in body.lines if avatar_token in line] == [f"avatar: {body.avatar}"]
    files = [p for p in body.data.rglob("*") if p.is_file()]
    assert any(p.name == "session-summary.json" for p in files) and any(p.name == "web.log" for p in files)
    assert [p for p in files if token.encode() in p.read_bytes() or avatar_token.encode() in p.read_bytes()] == []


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
