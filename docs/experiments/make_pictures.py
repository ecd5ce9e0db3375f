"""Regenerate the README's pictures of the experiment commands: ``.venv/bin/python docs/experiments/make_pictures.py``.

Runs each command in a temporary folder, as a user would, and keeps its figures and a picture of what
it printed (rendered with Matplotlib in a monospace font).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from matplotlib.figure import Figure

HERE = Path(__file__).resolve().parent


def manami(*args: str, cwd: Path) -> str:
    done = subprocess.run([sys.executable, "-m", "services.cli", *args], cwd=cwd, capture_output=True, text=True,
                          check=True, stdin=subprocess.DEVNULL, env={"COLUMNS": "110", "PATH": "/usr/bin:/bin"})
    return done.stdout


def terminal_picture(command: str, text: str, path: Path) -> None:
    lines = [f"$ {command}", *text.rstrip("\n").splitlines()]
    width = max(len(line) for line in lines)
    figure = Figure(figsize=(0.068 * width + 0.3, 0.16 * len(lines) + 0.25))
    figure.patch.set_facecolor("#1e1e1e")
    figure.text(0.01, 0.98, "\n".join(lines), family="DejaVu Sans Mono", fontsize=8, color="#e8e8e8", va="top")
    figure.savefig(path, dpi=80, facecolor=figure.get_facecolor())


def main() -> None:
    with tempfile.TemporaryDirectory() as folder:
        work = Path(folder)
        transcript = []
        for n in range(1, 7):
            out = manami("experiment", "run", f"S0{n}", "--simulated", "--steps", "100", "--pause", "0", cwd=work)
            if n <= 2:
                transcript.append(out)
        terminal_picture("manami experiment run S01 --simulated --steps 100 --pause 0   (then S02)",
                         "".join(transcript), HERE / "experiment-run.png")
        terminal_picture("manami experiment status", manami("experiment", "status", cwd=work),
                         HERE / "experiment-status.png")
        terminal_picture("manami analyze", manami("analyze", cwd=work), HERE / "analyze-study.png")
        terminal_picture("manami analyze --paper", manami("analyze", "--paper", "--out", "paper", cwd=work),
                         HERE / "analyze-paper.png")
        shutil.copy(work / "paper" / "paper-questionnaire.png", HERE / "paper-questionnaire.png")
        manami("figures", cwd=work)
        shutil.copy(work / "data/study/figures/fig7-q-tables.png", HERE / "fig7-q-tables.png")
        shutil.copy(work / "data/study/figures/fig8-talk.png", HERE / "fig8-talk.png")
        out = manami("virtual", "--participants", "2000", "--steps", "300", "--quiet", cwd=work)
        terminal_picture("manami virtual --participants 2000 --steps 300", out, HERE / "virtual-table.png")
        shutil.copy(work / "data/virtual/engagement.png", HERE / "virtual-engagement.png")
        shutil.copy(work / "data/virtual/questionnaire.png", HERE / "virtual-questionnaire.png")


if __name__ == "__main__":
    main()
