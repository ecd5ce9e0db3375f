"""A simulated person fitted to the paper: virtual studies of 6 + 6 people that answer as its participants did.

What is fitted (``PARAMETERS``): the person's boredom per presentation of a category and of an
action, the recovery per step, the engagement noise, the questionnaire's answer noise and the spread
of preferences (uniform in [low, 1]). Every participant has the same rates (``vary_boredom`` off):
the spread between people comes from their preferences and their noise.

What it is fitted to (``TARGETS``): the paper's questionnaire means and SDs for both algorithms
(section 3), the SDs taken as the expected SD of a group of 6 (the mean of the sample SD over many
virtual groups of 6), and Fig. 8's shape: in four of the six participants FRAC-Q-learning drew more
talk (a higher mean talk score) than Q-learning, so the share of such people is a target of 4/6.

How: SciPy's ``differential_evolution`` on the weighted squared error (``loss``), every evaluation a
virtual study of ``PEOPLE`` people per algorithm with fixed seeds (common random numbers, so the
objective is a deterministic function). The uncertainty: the whole fit repeated with other seeds (new
people, new noise, another start): the SD of the fitted values over those fits. A session is ``STEPS`` steps
(10 minutes at about 10 s a step, the simulated part's default).

Reproduce the shipped values: ``python -m services.experiments.calibration`` (a few minutes, niced).
"""

from __future__ import annotations

import json
import math
import sys
import time
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

import msgspec
import numpy as np

from services.experiments.analysis import PAPER, PAPER_N
from services.participant.settings import PersonParams

if TYPE_CHECKING:
    from services.experiments.virtual import VirtualConfig

PARAMETERS: tuple[str, ...] = (
    "category_boredom",
    "action_boredom",
    "recovery",
    "noise",
    "answer_noise",
    "preference_low",
)
BOUNDS: dict[str, tuple[float, float]] = {
    "category_boredom": (0.0, 0.6),
    "action_boredom": (0.0, 0.95),
    "recovery": (0.3, 0.99),
    "noise": (0.0, 0.3),
    "answer_noise": (0.0, 2.0),
    "preference_low": (0.0, 0.9),
}
#: Fig. 8: four of six participants talked more with FRAC-Q-learning
TALK_SHARE = 4 / 6
#: target -> (value, scale): the loss is the sum of ((simulated - value) / scale)^2
TARGETS: dict[str, tuple[float, float]] = {
    **{
        f"{q}_{alg}_{stat}": (PAPER[q][i][j], 0.25)
        for q in PAPER
        for i, alg in enumerate(("frac", "q"))
        for j, stat in enumerate(("mean", "sd"))
    },
    "talk_more_with_frac": (TALK_SHARE, 0.1),
}
STEPS = 60
PEOPLE = 600  # 100 groups of 6 per evaluation
DATA_FILE = "person-paper.json"


def config_for(theta: dict[str, float], people: int = PEOPLE, seed: int = 0, steps: int = STEPS) -> VirtualConfig:
    from services.experiments.virtual import VirtualConfig

    person = PersonParams(
        category_boredom=theta["category_boredom"],
        action_boredom=theta["action_boredom"],
        recovery=theta["recovery"],
        noise=theta["noise"],
    )
    return VirtualConfig(
        participants=people,
        steps=steps,
        algorithms=("frac", "q"),
        seed=seed,
        vary_boredom=False,
        answer_noise=theta["answer_noise"],
        person=person,
        preference_range=(theta["preference_low"], 1.0),
    )


def simulate(theta: dict[str, float], seed: int = 0, people: int = PEOPLE, steps: int = STEPS) -> dict[str, float]:
    """The targets' statistics of a virtual study with ``theta``: means, SDs of groups of 6, talk share."""
    from services.experiments.population import Scorer
    from services.experiments.virtual import run_virtual

    config = config_for(theta, people, seed, steps)
    result = run_virtual(config, keep_trace=True)
    groups = people // PAPER_N
    out: dict[str, float] = {}
    for alg in ("frac", "q"):
        run = result.runs[alg]
        for question in PAPER:
            answers = run.answers(question)[: groups * PAPER_N].astype(float)
            out[f"{question}_{alg}_mean"] = float(answers.mean())
            out[f"{question}_{alg}_sd"] = float(answers.reshape(groups, PAPER_N).std(axis=1, ddof=1).mean())
    scorer = Scorer(config.person, config.learner.rewards)
    talk = {}
    for alg in ("frac", "q"):
        trace = result.runs[alg].trace
        assert trace is not None  # run with keep_trace
        talk[alg] = np.mean([scorer.talk[r.talk_windows] for r in trace.readings], axis=0)
    out["talk_more_with_frac"] = float(np.mean(talk["frac"] > talk["q"]))
    return out


def loss(vector: np.ndarray, seed: int = 0, people: int = PEOPLE) -> float:
    statistics = simulate(dict(zip(PARAMETERS, map(float, vector))), seed, people)
    return float(sum(((statistics[k] - v) / s) ** 2 for k, (v, s) in TARGETS.items()))


def fit(seed: int = 0, maxiter: int = 25, popsize: int = 8, people: int = PEOPLE) -> tuple[dict[str, float], float]:
    """The parameters of least loss (SciPy's differential evolution) and that loss."""
    from scipy.optimize import differential_evolution

    result = differential_evolution(
        loss,
        [BOUNDS[p] for p in PARAMETERS],
        args=(seed, people),
        seed=seed,
        maxiter=maxiter,
        popsize=popsize,
        tol=1e-3,
        polish=False,
        init="sobol",
    )
    return dict(zip(PARAMETERS, map(float, result.x))), float(result.fun)


class FittedPerson(msgspec.Struct, frozen=True, kw_only=True):
    """The shipped fit: its values, their spread over seeds, what it reproduces and how it was made."""

    parameters: dict[str, float]
    uncertainty: dict[str, float]  # SD over the whole fit repeated with other seeds (new people, new noise)
    refits: tuple[dict[str, float], ...]  # those fits' values, seeds[1:]
    loss: float
    targets: dict[str, float]
    fitted: dict[str, float]  # the targets' statistics at the fitted values, seed 0
    held_out: dict[str, float]  # ... with people the fit never saw (seed 99)
    rms_error: float  # of the means and SDs, in answer points, seed 0
    rms_error_held_out: float
    steps: int
    people: int
    seeds: tuple[int, ...]
    seconds: float
    note: str


def _rms(statistics: dict[str, float]) -> float:
    keys = [k for k in TARGETS if k != "talk_more_with_frac"]
    return math.sqrt(sum((statistics[k] - TARGETS[k][0]) ** 2 for k in keys) / len(keys))


def calibrate(seeds: tuple[int, ...] = (0, 1, 2, 3), maxiter: int = 25, popsize: int = 8) -> FittedPerson:
    started = time.perf_counter()
    best, best_loss = fit(seeds[0], maxiter, popsize)
    refits = [fit(seed, maxiter, popsize)[0] for seed in seeds[1:]]
    spread = {p: float(np.std([r[p] for r in [best, *refits]], ddof=1)) if refits else math.nan for p in PARAMETERS}
    fitted, held_out = simulate(best, seeds[0]), simulate(best, 99)
    return FittedPerson(
        parameters=best,
        uncertainty=spread,
        refits=tuple(refits),
        loss=best_loss,
        targets={k: v for k, (v, _) in TARGETS.items()},
        fitted=fitted,
        held_out=held_out,
        rms_error=_rms(fitted),
        rms_error_held_out=_rms(held_out),
        steps=STEPS,
        people=PEOPLE,
        seeds=seeds,
        seconds=time.perf_counter() - started,
        note=(
            "Fitted by services/experiments/calibration.py (python -m services.experiments.calibration): "
            "SciPy differential_evolution on the weighted squared error between virtual studies "
            f"({PEOPLE} people per algorithm, {STEPS} steps, seed {seeds[0]}) and the paper's questionnaire "
            "means and SDs (SD of groups of 6) and Fig. 8's 4 of 6; uncertainty: SD of the fitted values over "
            f"the same fit with seeds {list(seeds)} (other people, other noise, another start); held_out: the "
            "fitted values with new people (seed 99)."
        ),
    )


def load_fitted() -> FittedPerson:
    text = resources.files("services.experiments").joinpath(DATA_FILE).read_bytes()
    return msgspec.json.decode(text, type=FittedPerson)


def virtual_settings(theta: dict[str, float]) -> dict[str, Any]:
    """VirtualConfig fields for the person ``theta`` describes."""
    config = config_for(theta)
    return {
        "person": config.person,
        "vary_boredom": False,
        "answer_noise": config.answer_noise,
        "preference_range": config.preference_range,
    }


def person_from_argument(value: str) -> dict[str, Any]:
    """VirtualConfig fields for ``--person``: ``paper`` (the shipped fit), ``default``, or a JSON file
    holding PersonParams (with ``answer_noise`` and ``preference_low`` beside them, optional)."""
    if value == "paper":
        return virtual_settings(load_fitted().parameters)
    if value == "default":
        return {}
    file = Path(value)
    try:
        data = json.loads(file.read_text(encoding="utf-8"))
        extra = {k: data.pop(k) for k in ("answer_noise", "preference_low") if k in data}
        person = msgspec.convert(data, PersonParams)
    except OSError as exc:
        raise ValueError(f"--person {value}: not 'paper', 'default' or a readable file: {exc.strerror}") from None
    except (json.JSONDecodeError, msgspec.ValidationError, AttributeError) as exc:
        raise ValueError(f"--person {value}: not PersonParams as JSON: {exc}") from None
    settings: dict[str, Any] = {"person": person, "vary_boredom": False}
    if "answer_noise" in extra:
        settings["answer_noise"] = float(extra["answer_noise"])
    if "preference_low" in extra:
        settings["preference_range"] = (float(extra["preference_low"]), 1.0)
    return settings


def main(argv: list[str] | None = None) -> int:
    import argparse

    parser = argparse.ArgumentParser(
        prog="python -m services.experiments.calibration", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--out", default=str(Path(__file__).with_name(DATA_FILE)), help="where to write the fit")
    parser.add_argument("--maxiter", type=int, default=25)
    parser.add_argument("--popsize", type=int, default=8)
    args = parser.parse_args(argv)
    fitted = calibrate(maxiter=args.maxiter, popsize=args.popsize)
    Path(args.out).write_bytes(msgspec.json.format(msgspec.json.encode(fitted), indent=2) + b"\n")
    print(json.dumps(msgspec.to_builtins(fitted), indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
