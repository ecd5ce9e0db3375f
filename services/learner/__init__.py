"""The learner: FRAC-Q-learning and traditional Q-learning exactly as the paper defines them, and
the virtual study's baselines, all behind one interface (``Learner``) and one registry (``ALGORITHMS``).

>>> from services.learner import FracQLearning, estimate_state, reward_for
>>> learner = FracQLearning(seed=1)
>>> choice = learner.choose(learner.state)
>>> next_state = estimate_state(talk_seconds=9, distance_cm=35, emotion="happy")
>>> outcome = learner.learn(learner.state, choice, reward_for(next_state), next_state)
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from services.learner.algorithms import (
        ALGORITHMS,
        Choice,
        DiscountedUCB,
        EpsilonGreedy,
        FracQLearning,
        Learner,
        LearnerState,
        Outcome,
        QLearning,
        RandomChoice,
        RecoveringUCB,
        make_learner,
    )
    from services.learner.params import (
        DEFAULT_PARAMS,
        LearnerParams,
    )
    from services.learner.persistence import (
        Checkpoint,
        CheckpointError,
        Checkpointer,
        load_learner,
        save_learner,
    )
    from services.learner.scoring import (
        EMOTION_SCORES,
        INITIAL_STATE,
        N_STATES,
        REWARDS,
        distance_score,
        emotion_score,
        estimate_state,
        reward_for,
        state_from_score,
        talk_score,
        total_score,
    )

#: where each public name lives; loaded on first use, so a process that needs only this package's
#: settings (services/learner/settings.py, through services/common/config.py) loads no learner
_HOME = {
    **dict.fromkeys(
        (
            "ALGORITHMS",
            "Choice",
            "DiscountedUCB",
            "EpsilonGreedy",
            "FracQLearning",
            "Learner",
            "LearnerState",
            "Outcome",
            "QLearning",
            "RandomChoice",
            "RecoveringUCB",
            "make_learner",
        ),
        "algorithms",
    ),
    **dict.fromkeys(("DEFAULT_PARAMS", "LearnerParams"), "params"),
    **dict.fromkeys(("Checkpoint", "CheckpointError", "Checkpointer", "load_learner", "save_learner"), "persistence"),
    **dict.fromkeys(
        (
            "EMOTION_SCORES",
            "INITIAL_STATE",
            "N_STATES",
            "REWARDS",
            "distance_score",
            "emotion_score",
            "estimate_state",
            "reward_for",
            "state_from_score",
            "talk_score",
            "total_score",
        ),
        "scoring",
    ),
}

__all__ = [
    "ALGORITHMS",
    "Checkpoint",
    "CheckpointError",
    "Checkpointer",
    "Choice",
    "DEFAULT_PARAMS",
    "DiscountedUCB",
    "EMOTION_SCORES",
    "EpsilonGreedy",
    "FracQLearning",
    "INITIAL_STATE",
    "Learner",
    "LearnerParams",
    "LearnerState",
    "N_STATES",
    "Outcome",
    "QLearning",
    "REWARDS",
    "RandomChoice",
    "RecoveringUCB",
    "distance_score",
    "emotion_score",
    "estimate_state",
    "load_learner",
    "make_learner",
    "reward_for",
    "save_learner",
    "state_from_score",
    "talk_score",
    "total_score",
]


def __getattr__(name: str) -> Any:
    home = _HOME.get(name)
    if home is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{home}"), name)
