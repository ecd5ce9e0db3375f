"""FRAC-Q-learning and traditional Q-learning, step by step (the paper's sections 2.1.6 to 2.1.9).

The per-step path works on Python floats: for a 4 x 5 table that is faster than NumPy calls.
"""

from __future__ import annotations

import math
import operator
import random
from typing import TYPE_CHECKING, ClassVar

import msgspec

from protocol.catalogue import Catalogue, load_catalogue
from services.learner.params import DEFAULT_PARAMS, LearnerParams
from services.learner.scoring import INITIAL_STATE, N_STATES

if TYPE_CHECKING:
    import numpy as np


class Choice(msgspec.Struct, frozen=True):
    """What the learner chose. ``column`` is the Q-table column the step updates."""

    category: int
    action: str
    column: int
    rank: int  # 1, 2, 3: the rank picked; 0: the uniform pick


class Outcome(msgspec.Struct, frozen=True):
    """What one ``learn`` did."""

    step: int
    forgot: bool
    penalty_count: int


_default_catalogue: Catalogue | None = None


def _catalogue_or_default(catalogue: Catalogue | None) -> Catalogue:
    global _default_catalogue
    if catalogue is not None:
        return catalogue
    if _default_catalogue is None:
        _default_catalogue = load_catalogue()
    return _default_catalogue


class Learner:
    """What both algorithms share: the Q-table, top-3 selection, the update, the penalty count."""

    algorithm: ClassVar[str]
    forgets: ClassVar[bool]

    def __init__(
        self,
        catalogue: Catalogue | None = None,
        params: LearnerParams | None = None,
        seed: int | None = None,
    ) -> None:
        self.catalogue = _catalogue_or_default(catalogue)
        self.params = params if params is not None else DEFAULT_PARAMS
        self.seed = seed
        self.rng = random.Random(seed)
        n = self._n_columns()
        if n < len(self.params.top_probabilities):
            raise ValueError(
                f"{self.algorithm} needs at least {len(self.params.top_probabilities)} choices to rank, "
                f"the catalogue {self.catalogue.source} gives {n}"
            )
        self._rows: list[list[float]] = [[0.0] * n for _ in range(N_STATES)]
        self.tau: list[int] = [self._tau_cap()] * self.catalogue.n_categories
        self.penalty_count = 0
        self.state = INITIAL_STATE
        self.step = 0
        cumulative, total = [], 0.0
        for p in self.params.top_probabilities:
            total += p
            cumulative.append(total)
        self._cumulative = tuple(cumulative)

    # --- the table ---------------------------------------------------------------------
    def _n_columns(self) -> int:
        raise NotImplementedError

    def _tau_cap(self) -> int:
        return math.ceil(self.params.t_s)

    # NumPy only here, imported when the table is asked for: the learner itself works on lists, and
    # a learner service that never asks does not pay NumPy's 14 MiB (the service's RSS limit is 40)
    @property
    def q(self) -> np.ndarray:
        """The Q-table (states x columns), a fresh NumPy copy."""
        import numpy as np

        return np.array(self._rows)

    @q.setter
    def q(self, table: np.ndarray) -> None:
        import numpy as np

        table = np.asarray(table, dtype=float)
        if table.shape != (N_STATES, self._n_columns()):
            raise ValueError(f"Q-table shape {table.shape} != {(N_STATES, self._n_columns())}")
        self._rows = table.tolist()

    def r_value(self, category: int) -> float:
        """R(c, tau_c) of eq. 3."""
        tau, t_s = self.tau[category], self.params.t_s
        return self.params.c_m * (t_s - tau) / t_s if tau < t_s else 0.0

    def values(self, state: int) -> list[float]:
        """The values ranked by ``choose`` in ``state``."""
        return list(self._rows[state])

    # --- choose --------------------------------------------------------------------------
    def _pick_column(self, values: list[float]) -> tuple[int, int]:
        rng = self.rng
        u = rng.random()
        for rank, threshold in enumerate(self._cumulative):
            if u < threshold:
                break
        else:
            return rng.randrange(len(values)), 0
        target = sorted(values, reverse=True)[rank]
        # random tie-breaking: the element at a rank is uniform among the values tied there
        tied = [i for i, v in enumerate(values) if v == target]
        column = tied[0] if len(tied) == 1 else tied[rng.randrange(len(tied))]
        return column, rank + 1

    def choose(self, state: int | None = None) -> Choice:
        """Choose in ``state`` (default: the current state S_t)."""
        s = self.state if state is None else _check_state(state)
        return self._choice(*self._pick_column(self.values(s)))

    def _choice(self, column: int, rank: int) -> Choice:
        raise NotImplementedError

    # --- learn ---------------------------------------------------------------------------
    def learn(self, state: int, choice: Choice, reward: float, next_state: int) -> Outcome:
        """One step: Q update (eq. 1 or 2), R timers, forgetting. S_t becomes ``next_state``."""
        state = _check_state(state)
        next_state = _check_state(next_state)
        if not 0 <= choice.column < len(self._rows[0]):
            raise ValueError(f"choice column {choice.column} is outside this {self.algorithm} table")
        p = self.params
        row = self._rows[state]
        best_next = max(self._rows[next_state])
        row[choice.column] += p.alpha * (reward + p.gamma * best_next - row[choice.column])
        self._after_update(choice)
        forgot = False
        if reward < 0:
            self.penalty_count += 1
            if self.forgets and self.penalty_count >= p.t_f:
                self._rows = [[0.0] * len(row) for _ in range(N_STATES)]
                self.penalty_count = 0
                forgot = True
        else:
            self.penalty_count = 0
        self.state = next_state
        self.step += 1
        return Outcome(step=self.step, forgot=forgot, penalty_count=self.penalty_count)

    def _after_update(self, choice: Choice) -> None:
        cap = self._tau_cap()
        tau = self.tau
        for c in range(len(tau)):
            if tau[c] < cap:
                tau[c] += 1
        tau[choice.category] = 0


class FracQLearning(Learner):
    """FRAC-Q-learning: Q over categories, minus R-values for recency; random action in the category."""

    algorithm = "frac"
    forgets = True

    def _n_columns(self) -> int:
        return self.catalogue.n_categories

    def values(self, state: int) -> list[float]:
        c_m, t_s = self.params.c_m, self.params.t_s
        return [
            q - (c_m * (t_s - tau) / t_s if tau < t_s else 0.0)
            for q, tau in zip(self._rows[state], self.tau)
        ]

    def _choice(self, column: int, rank: int) -> Choice:
        members = self.catalogue.actions_in[column]
        index = members[self.rng.randrange(len(members))] if len(members) > 1 else members[0]
        return Choice(category=column, action=self.catalogue.actions[index].id, column=column, rank=rank)


class QLearning(Learner):
    """Traditional Q-learning over all actions (eq. 1); it never forgets and has no R-values."""

    algorithm = "q"
    forgets = False

    def _n_columns(self) -> int:
        return self.catalogue.n_actions

    def _choice(self, column: int, rank: int) -> Choice:
        return Choice(
            category=self.catalogue.category_of[column],
            action=self.catalogue.actions[column].id,
            column=column,
            rank=rank,
        )


ALGORITHMS: dict[str, type[Learner]] = {"frac": FracQLearning, "q": QLearning}


def make_learner(
    algorithm: str, catalogue: Catalogue | None = None, params: LearnerParams | None = None, seed: int | None = None
) -> Learner:
    try:
        kind = ALGORITHMS[algorithm]
    except KeyError:
        raise ValueError(f"unknown algorithm {algorithm!r}; expected one of {sorted(ALGORITHMS)}") from None
    return kind(catalogue=catalogue, params=params, seed=seed)


def _check_state(state: int) -> int:
    try:
        s = operator.index(state)
    except TypeError:
        raise ValueError(f"state {state!r} is not a whole number 0..{N_STATES - 1}") from None
    if not 0 <= s < N_STATES:
        raise ValueError(f"state {state!r} is outside 0..{N_STATES - 1}")
    return s
