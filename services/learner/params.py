"""Learner parameters: Table 1 of the paper, and the selection rule of section 2.1.7."""

from __future__ import annotations

import math
from typing import Annotated

import msgspec

from services.learner.scoring import REWARDS

_Positive = Annotated[float, msgspec.Meta(gt=0)]
_Unit = Annotated[float, msgspec.Meta(ge=0, le=1)]


class LearnerParams(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """Every parameter of the learner; the defaults are the paper's (Table 1, sections 2.1.5, 2.1.7).

    alpha: learning rate. gamma: discount factor.
    t_f: consecutive penalties that make FRAC-Q-learning forget (reset its Q-table).
    c_m: the largest R-value (recency penalty). t_s: steps over which the R-value fades to 0.
    top_probabilities: chance of picking rank 1, 2, 3. uniform_probability: chance of a uniform pick.
    rewards: reward for S_{t+1} = 0, 1, 2, 3.
    """

    alpha: _Unit = 0.9
    gamma: _Unit = 0.5
    t_f: Annotated[int, msgspec.Meta(ge=1)] = 10
    c_m: _Positive = 15.0
    t_s: _Positive = 3.0
    top_probabilities: tuple[_Unit, ...] = (0.60, 0.25, 0.13)
    uniform_probability: _Unit = 0.02
    rewards: tuple[float, float, float, float] = REWARDS

    def __post_init__(self) -> None:
        # Meta constraints hold for decoded files; direct construction is checked here
        for name, ok in (
            ("alpha", 0 <= self.alpha <= 1),
            ("gamma", 0 <= self.gamma <= 1),
            ("t_f", self.t_f >= 1),
            ("c_m", self.c_m > 0),
            ("t_s", self.t_s > 0),
            ("uniform_probability", 0 <= self.uniform_probability <= 1),
            ("top_probabilities", all(0 <= p <= 1 for p in self.top_probabilities)),
        ):
            if not ok:
                raise ValueError(f"learner parameter {name} = {getattr(self, name)!r} is out of range")
        total = sum(self.top_probabilities) + self.uniform_probability
        if not self.top_probabilities or not math.isclose(total, 1.0, abs_tol=1e-9):
            raise ValueError(
                f"top_probabilities {self.top_probabilities} and uniform_probability "
                f"{self.uniform_probability} must add up to 1 (they add up to {total:g})"
            )


DEFAULT_PARAMS = LearnerParams()
