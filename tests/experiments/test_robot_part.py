"""A study participant's two parts on the real multi-process robot (``manami up``), then the figures."""

import json
import subprocess

import pytest

from services.learner import load_learner
from services.learner.steplog import read_steps

pytestmark = pytest.mark.slow


def test_both_parts_run_on_manami_up_and_feed_the_figures(bare_robot):
    study = bare_robot.folder / "study"
    result = bare_robot.manami(
        "experiment", "run", "P02", "--study", str(study), "--duration", "4", "--pause", "0",
        "--config", str(bare_robot.config), "--questionnaire", "skip", timeout=240,
    )
    session = json.loads((study / "P02" / "session.json").read_text())
    assert session["order"] == "BA"
    for part, algorithm in (("A", "frac"), ("B", "q")):
        folder = study / "P02" / f"{part}-{algorithm}"
        records = list(read_steps(folder / f"steps-{algorithm}.jsonl"))
        assert len(records) >= 3, result.stdout
        assert [r.step for r in records] == list(range(1, len(records) + 1))
        assert {r.algorithm for r in records} == {algorithm}
        saved = load_learner(folder / f"learner-{algorithm}.json")
        assert saved.step == len(records)
    figures = subprocess.run(bare_robot.argv("figures", "--study", str(study)), capture_output=True, text=True,
                             timeout=120, check=True)
    assert (study / "figures" / "fig7-q-tables.png").stat().st_size > 0, figures.stdout
    assert (study / "figures" / "fig8-talk.png").stat().st_size > 0
