"""The one algorithm registry: each algorithm's name, its per-step class, and one line for ``--help``.

Light on purpose (no NumPy, no learner code): the config checks ``learner.algorithm`` against it in
every process, and a sensor's process must not load the learner. ``services.learner.algorithms``
builds ``ALGORITHMS`` (name -> class) from it, and ``services.experiments.policies`` keys the
vectorized twins by the same names; both refuse to import when a name is missing.
docs/adding-an-algorithm.md says how to add one.
"""

from __future__ import annotations

import argparse

import msgspec


class Entry(msgspec.Struct, frozen=True):
    #: the per-step class's name in services/learner/algorithms.py
    learner: str
    description: str


REGISTRY: dict[str, Entry] = {
    "frac": Entry("FracQLearning", "FRAC-Q-learning (Q over categories, R-values, random action, forgetting)"),
    "q": Entry("QLearning", "traditional Q-learning over all actions"),
    "random": Entry("RandomChoice", "an action uniformly among all, no learning"),
    "egreedy": Entry("EpsilonGreedy", "epsilon-greedy over categories, recency-weighted mean reward"),
    "ducb": Entry("DiscountedUCB", "discounted UCB over categories (Garivier & Moulines 2011)"),
    "recovering": Entry("RecoveringUCB", "recovering bandit: mean reward per category and delay since last chosen, UCB"),
}
ALGORITHM_NAMES: tuple[str, ...] = tuple(REGISTRY)


def describe(name: str) -> str:
    return REGISTRY[check_algorithm(name)].description


def algorithm_help() -> str:
    """One line per algorithm, for a command's ``--help``."""
    return "; ".join(f"{name}: {entry.description}" for name, entry in REGISTRY.items())


def check_algorithm(name: str, what: str = "algorithm") -> str:
    """``name`` if it is registered, else ValueError naming the choices."""
    if name not in REGISTRY:
        raise ValueError(f"{what} {name!r} is unknown; expected one of {', '.join(REGISTRY)}")
    return name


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
