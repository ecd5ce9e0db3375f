"""Regenerate what the manual shows of the experiment commands: ``.venv/bin/python docs/experiments/make_docs.py``.

Runs each command in a temporary folder, as a user would, and writes what it printed into its
page, docs/experiments.md, as a text block (between ``<!-- output: NAME -->`` and ``<!-- end of output -->``), and the
figures it made into docs/experiments/. tests/experiments/test_docs.py runs the same commands and
checks that the page's blocks are what they print (timings aside).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
#: the manual's page of the experiment commands (it was the README's "Experiments")
PAGE = ROOT / "docs" / "experiments.md"
BLOCK = re.compile(r"(<!-- output: (?P<name>[\w-]+) -->\n```text\n)(?P<text>.*?)(```\n<!-- end of output -->)", re.S)
#: what changes from run to run: how long something took
TIMING = re.compile(r"\d+\.\d+ s\b")


def manami(*args: str, cwd: Path) -> str:
    environment = {"COLUMNS": "110", "PATH": os.environ.get("PATH", "/usr/bin:/bin"),
                   "PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, "-m", "services.cli", *args], cwd=cwd, capture_output=True, text=True,
                          check=True, stdin=subprocess.DEVNULL, env=environment, timeout=300)
    return done.stdout


def shown(command: str, output: str) -> str:
    return f"$ {command}\n{output}"


def transcripts(work: Path) -> dict[str, str]:
    """Each block's text: the commands (``$ ...``) and what they printed, run in ``work``."""
    runs = []
    for n in range(1, 7):
        command = ("experiment", "run", f"S0{n}", "--simulated", "--steps", "100")
        out = manami(*command, cwd=work)
        if n <= 2:
            runs.append(shown("manami " + " ".join(command), out))
    return {
        "experiment-run": "".join(runs),
        "experiment-status": shown("manami experiment status", manami("experiment", "status", cwd=work)),
        "analyze-study": shown("manami analyze", manami("analyze", cwd=work)),
        "analyze-paper": shown("manami analyze --paper", manami("analyze", "--paper", cwd=work)),
        "virtual-table": shown("manami virtual --participants 1000 --steps 300 --quiet",
                               manami("virtual", "--participants", "1000", "--steps", "300", "--quiet", cwd=work)),
    }


def page_blocks(text: str) -> dict[str, str]:
    return {match["name"]: match["text"] for match in BLOCK.finditer(text)}


def with_blocks(text: str, blocks: dict[str, str]) -> str:
    missing = set(blocks) - set(page_blocks(text))
    if missing:
        raise ValueError(f"{PAGE.relative_to(ROOT)} has no block for {sorted(missing)}")
    return BLOCK.sub(lambda m: m.group(1) + blocks[m["name"]] + m.group(4), text)


def masked(text: str) -> str:
    return TIMING.sub("N s", text)


def main() -> None:
    with tempfile.TemporaryDirectory() as folder:
        work = Path(folder)
        blocks = transcripts(work)
        PAGE.write_text(with_blocks(PAGE.read_text(), blocks))
        shutil.copy(work / "data/analysis/paper-questionnaire.png", HERE / "paper-questionnaire.png")
        manami("figures", cwd=work)
        shutil.copy(work / "data/study/figures/fig7-q-tables.png", HERE / "fig7-q-tables.png")
        shutil.copy(work / "data/study/figures/fig8-talk.png", HERE / "fig8-talk.png")
        shutil.copy(work / "data/virtual/engagement.png", HERE / "virtual-engagement.png")
        shutil.copy(work / "data/virtual/questionnaire.png", HERE / "virtual-questionnaire.png")


if __name__ == "__main__":
    main()
