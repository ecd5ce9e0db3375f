"""The README's commands are the project's: every `manami ...` line of its shell blocks parses with
the real command line (a flag a command does not take fails here, as it would for a reader), and its
statements about counts match the code."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from services.cli import parse

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def readme_commands() -> list[str]:
    commands = []
    for block in re.findall(r"```sh\n(.*?)```", README, re.S):
        for line in block.splitlines():
            line = line.split(" #", 1)[0].strip().removeprefix("sudo -u manami ").removeprefix("sudo ")
            line = re.sub(r"^(MANAMI\w*=\S+ )+", "", line)
            for part in re.split(r"\s*(?:&&|;|&)\s*", line):
                part = part.strip()
                if re.match(r"(\.venv/bin/)?manami ", part):
                    commands.append(part)
    return commands


COMMANDS = readme_commands()


def test_the_readme_has_commands_to_check() -> None:
    assert len(COMMANDS) > 25


@pytest.mark.parametrize("line", COMMANDS)
def test_every_manami_command_of_the_readme_parses(line: str) -> None:
    argv = shlex.split(line.replace("$s", "audio"))[1:]
    try:
        parse(argv)
    except SystemExit as exc:
        pytest.fail(f"README: `{line}` is refused by the command line (exit {exc.code})")


def test_the_readme_lists_every_fault_scenario() -> None:
    from services.faults import SCENARIOS

    section = README[README.index("### `manami faults`") : README.index("## Deployment")]
    listed = re.findall(r"^- `([\w-]+)`:", section, re.M)
    assert listed == list(SCENARIOS)
    assert "all five scenarios" in section and len(SCENARIOS) == 5


def test_the_readme_names_the_files_analyze_writes() -> None:
    from services.cli import build_parser

    help_text = build_parser("analyze").format_help() + " ".join(
        a.help or "" for a in build_parser("analyze")._subparsers._group_actions[0].choices["analyze"]._actions
    )
    for name in ("analysis-questionnaire.png", "paper-questionnaire.png", "data/analysis"):
        assert name in help_text and name in README
    assert "takes no seed" not in README and "learner.seed" in README
    assert "--voice ja" in README
