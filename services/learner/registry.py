"""The one algorithm registry: each algorithm's name, what it is, and where its per-step learner lives.

Names and descriptions only, and the class as a ``"module:Class"`` string, as the back-end
registries are: the config checks a name here, and the launcher lists the algorithms
(``manami up --help``), without loading the learner (a sensor's process reads the same config).
``ALGORITHMS`` in services/learner/algorithms.py is this table with the classes loaded, and checks
they agree.
"""

from __future__ import annotations

import argparse
from typing import NamedTuple


class Registered(NamedTuple):
    """One algorithm: its per-step learner (``"module:Class"``) and one line for ``--help``."""

    target: str
    description: str


#: name -> its per-step learner and its description; in the order ``--help`` lists them
REGISTRY: dict[str, Registered] = {
    "frac": Registered(
        "services.learner.algorithms:FracQLearning",
        "FRAC-Q-learning (Q over categories, R-values, random action, forgetting)",
    ),
    "q": Registered("services.learner.algorithms:QLearning", "traditional Q-learning over all actions"),
    "random": Registered("services.learner.algorithms:RandomChoice", "an action uniformly among all, no learning"),
    "egreedy": Registered(
        "services.learner.algorithms:EpsilonGreedy", "epsilon-greedy over categories, recency-weighted mean reward"
    ),
    "ducb": Registered(
        "services.learner.algorithms:DiscountedUCB", "discounted UCB over categories (Garivier & Moulines 2011)"
    ),
    "recovering": Registered(
        "services.learner.algorithms:RecoveringUCB",
        "recovering bandit: mean reward per category and delay since last chosen, UCB",
    ),
}
ALGORITHM_NAMES: tuple[str, ...] = tuple(REGISTRY)


def check_algorithm(name: str, what: str = "algorithm") -> str:
    """``name`` if it is registered, else ValueError naming the choices."""
    if name not in REGISTRY:
        raise ValueError(f"{what} {name!r} is unknown; expected one of {', '.join(REGISTRY)}")
    return name


def algorithm_help() -> str:
    """Every algorithm with its description, for a command's ``--help``."""
    return "; ".join(f"{name}: {entry.description}" for name, entry in REGISTRY.items())


def algorithm_list(text: str) -> list[str]:
    """``frac,ducb`` -> the registered names, each once; for argparse: a bad name is shown naming the choices."""
    names = [name.strip() for name in text.split(",") if name.strip()]
    try:
        for name in names:
            check_algorithm(name)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    if not names or len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(f"{text!r}: expected distinct names from {', '.join(REGISTRY)}")
    return names
