"""The manual's commands are the project's: every `manami ...` line of the shell blocks of the README
and of the site's pages (docs/*.md) parses with the real command line (a flag a command does not take
fails here, as it would for a reader), and its statements about counts match the code."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from services.cli import parse

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
#: the front page and every page of the manual (mkdocs.yml's docs_dir)
PAGES = [ROOT / "README.md", *sorted(DOCS.glob("*.md"))]


def page(name: str) -> str:
    """The text of one page of the manual, docs/NAME."""
    return (DOCS / name).read_text()


def manual_commands() -> list[tuple[str, str]]:
    """(page, command) for every `manami ...` command of every page's shell blocks."""
    commands = []
    for path in PAGES:
        for block in re.findall(r"```sh\n(.*?)```", path.read_text(), re.S):
            for line in block.splitlines():
                line = line.split(" #", 1)[0].strip().removeprefix("sudo -u manami ").removeprefix("sudo ")
                line = re.sub(r"^(MANAMI\w*=\S+ )+", "", line)
                for part in re.split(r"\s*(?:&&|;|&)\s*", line):
                    part = part.strip()
                    if re.match(r"(\.venv/bin/)?manami ", part):
                        commands.append((path.relative_to(ROOT).as_posix(), part))
    return commands


COMMANDS = manual_commands()


def test_the_manual_has_commands_to_check() -> None:
    assert len(COMMANDS) > 25
    # the pages the commands were moved to from the README are read (a glob that found none would pass)
    read = {where for where, _ in COMMANDS}
    assert {"docs/robot.md", "docs/experiments.md", "docs/deployment.md", "docs/security.md"} <= read


@pytest.mark.parametrize(("where", "line"), COMMANDS)
def test_every_manami_command_of_the_manual_parses(where: str, line: str) -> None:
    argv = shlex.split(line.replace("$s", "audio"))[1:]
    try:
        parse(argv)
    except SystemExit as exc:
        pytest.fail(f"{where}: `{line}` is refused by the command line (exit {exc.code})")


def test_the_manual_lists_every_fault_scenario() -> None:
    from services.faults import SCENARIOS

    reliability = page("reliability.md")
    section = reliability[reliability.index("## `manami faults`") :]
    listed = re.findall(r"^- `([\w-]+)`:", section, re.M)
    assert listed == list(SCENARIOS)
    assert "all six scenarios" in section and len(SCENARIOS) == 6


def test_the_manual_names_the_files_analyze_writes() -> None:
    from services.cli import build_parser

    help_text = build_parser("analyze").format_help() + " ".join(
        a.help or "" for a in build_parser("analyze")._subparsers._group_actions[0].choices["analyze"]._actions
    )
    experiments = page("experiments.md")
    for name in ("analysis-questionnaire.png", "paper-questionnaire.png", "data/analysis"):
        assert name in help_text and name in experiments
    assert not any("takes no seed" in path.read_text() for path in PAGES) and "learner.seed" in experiments
    assert "--voice ja" in page("deployment.md")
