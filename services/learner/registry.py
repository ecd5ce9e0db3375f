"""The one algorithm registry: each algorithm's name and where its per-step learner lives.

Names only, as the back-end registries are (``"module:Class"``): the config checks a name here
without loading the learner (a sensor's process reads the same config). ``ALGORITHMS`` in
services/learner/algorithms.py is this table with the classes loaded, and checks they agree.
"""

from __future__ import annotations

#: name -> "module:Class" of its per-step learner; in the order ``--help`` lists them
ALGORITHM_CLASSES: dict[str, str] = {
    "frac": "services.learner.algorithms:FracQLearning",
    "q": "services.learner.algorithms:QLearning",
    "random": "services.learner.algorithms:RandomChoice",
    "egreedy": "services.learner.algorithms:EpsilonGreedy",
    "ducb": "services.learner.algorithms:DiscountedUCB",
    "recovering": "services.learner.algorithms:RecoveringUCB",
}
ALGORITHM_NAMES: tuple[str, ...] = tuple(ALGORITHM_CLASSES)


def check_algorithm(name: str, what: str = "algorithm") -> str:
    """``name`` if it is registered, else ValueError naming the choices."""
    if name not in ALGORITHM_CLASSES:
        raise ValueError(f"{what} {name!r} is unknown; expected one of {', '.join(ALGORITHM_CLASSES)}")
    return name
