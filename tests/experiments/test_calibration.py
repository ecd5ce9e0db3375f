"""The person fitted to the paper: the shipped fit reproduces what it claims, and manami virtual uses it."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from services.experiments.analysis import PAPER
from services.experiments.calibration import (
    BOUNDS,
    PARAMETERS,
    TARGETS,
    load_fitted,
    loss,
    person_from_argument,
    simulate,
)
from services.testing import ROOT

DEFAULT_PERSON = {
    "category_boredom": 0.25,
    "action_boredom": 0.45,
    "recovery": 0.8,
    "noise": 0.08,
    "answer_noise": 0.5,
    "preference_low": 0.15,
}


def test_the_targets_are_the_papers_means_and_sds_and_fig8s_four_of_six() -> None:
    assert TARGETS["interest_frac_mean"][0] == 2.17 and TARGETS["interest_q_sd"][0] == 1.75
    assert TARGETS["boredom_hardness_frac_sd"][0] == 1.72 and TARGETS["boredom_hardness_q_mean"][0] == -1.8
    assert TARGETS["talk_more_with_frac"][0] == pytest.approx(4 / 6)
    assert len(TARGETS) == 4 * len(PAPER) + 1


def test_the_shipped_fit_reproduces_its_own_statistics_and_beats_the_default_person() -> None:
    fitted = load_fitted()
    assert set(fitted.parameters) == set(PARAMETERS)
    for name, value in fitted.parameters.items():
        low, high = BOUNDS[name]
        assert low <= value <= high, name
        assert fitted.uncertainty[name] >= 0
    again = simulate(fitted.parameters, seed=fitted.seeds[0], people=fitted.people, steps=fitted.steps)
    assert again == pytest.approx(fitted.fitted, abs=1e-12)  # the same seed, the same numbers
    vector = np.array([fitted.parameters[p] for p in PARAMETERS])
    assert loss(vector, fitted.seeds[0], fitted.people) == pytest.approx(fitted.loss, rel=1e-9)
    default = loss(np.array([DEFAULT_PERSON[p] for p in PARAMETERS]), fitted.seeds[0], fitted.people)
    assert fitted.loss < default / 2  # 104 against 231: the fit halves the error, no more (docs/experiments.md)
    keys = [k for k in TARGETS if k != "talk_more_with_frac"]
    rms = np.sqrt(np.mean([(fitted.fitted[k] - TARGETS[k][0]) ** 2 for k in keys]))
    assert fitted.rms_error == pytest.approx(rms)
    assert "python -m services.experiments.calibration" in fitted.note
    # the uncertainty is the SD over the fit at seed 0 and the refits with the other seeds
    for name in PARAMETERS:
        values = [fitted.parameters[name], *(r[name] for r in fitted.refits)]
        assert fitted.uncertainty[name] == pytest.approx(np.std(values, ddof=1))
    assert len(fitted.refits) == len(fitted.seeds) - 1


def test_person_arguments_and_a_bad_one(tmp_path) -> None:
    fitted = load_fitted().parameters
    paper = person_from_argument("paper")
    assert paper["person"].action_boredom == fitted["action_boredom"] and paper["vary_boredom"] is False
    assert paper["preference_range"] == (fitted["preference_low"], 1.0)
    assert person_from_argument("default") == {}
    file = tmp_path / "p.json"
    file.write_text(json.dumps({"recovery": 0.5, "answer_noise": 0.3}))
    mine = person_from_argument(str(file))
    assert mine["person"].recovery == 0.5 and mine["answer_noise"] == 0.3
    file.write_text(json.dumps({"recovery": "slow"}))
    with pytest.raises(ValueError, match=r"not PersonParams as JSON: Expected `float`, got `str` - at `\$.recovery`"):
        person_from_argument(str(file))
    with pytest.raises(ValueError, match="not 'paper', 'default' or a readable file"):
        person_from_argument(str(tmp_path / "missing.json"))


@pytest.mark.process
def test_manami_virtual_person_paper_runs_the_fitted_person(tmp_path) -> None:
    out = tmp_path / "v"
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "services.cli",
            "virtual",
            "--person",
            "paper",
            "--participants",
            "12",
            "--steps",
            "20",
            "--algorithms",
            "frac,q",
            "--quiet",
            "--no-plots",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    config = json.loads((out / "results.json").read_text())["config"]
    fitted = load_fitted().parameters
    assert config["person"]["category_boredom"] == fitted["category_boredom"]
    assert config["answer_noise"] == fitted["answer_noise"] and config["vary_boredom"] is False
    assert config["preference_range"] == [fitted["preference_low"], 1.0]
