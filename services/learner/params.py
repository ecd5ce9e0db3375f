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

    The baselines of the virtual study (``services.learner.algorithms``) read only their own:
    epsilon, step_size: epsilon-greedy's exploration chance and its recency-weighted step size.
    discount, xi: discounted UCB's per-step decay of counts and rewards, and its bonus scale.
    max_delay: the recovering bandit's longest delay told apart (1 .. max_delay steps since chosen).
    """

    alpha: _Unit = 0.9
    gamma: _Unit = 0.5
    t_f: Annotated[int, msgspec.Meta(ge=1)] = 10
    c_m: _Positive = 15.0
    t_s: _Positive = 3.0
    top_probabilities: tuple[_Unit, ...] = (0.60, 0.25, 0.13)
    uniform_probability: _Unit = 0.02
    rewards: tuple[float, float, float, float] = REWARDS
    epsilon: _Unit = 0.1
    step_size: Annotated[float, msgspec.Meta(gt=0, le=1)] = 0.3
    discount: Annotated[float, msgspec.Meta(gt=0, le=1)] = 0.9
    xi: _Positive = 0.6
    max_delay: Annotated[int, msgspec.Meta(ge=1)] = 6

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
            ("epsilon", 0 <= self.epsilon <= 1),
            ("step_size", 0 < self.step_size <= 1),
            ("discount", 0 < self.discount <= 1),
            ("xi", self.xi > 0),
            ("max_delay", self.max_delay >= 1),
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


def r_value(tau: int, params: LearnerParams) -> float:
    """R(c, tau_c) of eq. 3: C_m (t_s - tau) / t_s while tau < t_s, else 0 (the one place it is written)."""
    c_m, t_s = params.c_m, params.t_s
    return c_m * (t_s - tau) / t_s if tau < t_s else 0.0


def r_table(params: LearnerParams) -> tuple[float, ...]:
    """``r_value`` for tau = 0 .. ceil(t_s), the only timers there are (they stop at ceil(t_s))."""
    return tuple(r_value(tau, params) for tau in range(math.ceil(params.t_s) + 1))
