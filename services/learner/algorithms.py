"""Every algorithm that can drive the robot, step by step, behind one interface (``Learner``).

FRAC-Q-learning and traditional Q-learning are the paper's (sections 2.1.6 to 2.1.9); random,
epsilon-greedy, discounted UCB and the recovering bandit are the virtual study's baselines
(``services/experiments/policies.py`` holds the same rules vectorized over N participants, and
``tests/experiments/test_engine.py`` checks both agree). ``ALGORITHMS`` is the one registry: the
config, every command's ``--algorithm`` and the checkpoints take their names from it.

The baselines choose a category and then an action uniformly inside it (FRAC's randomizing
process), on the reward scaled to [0, 1] by the configured reward table.

The per-step path works on Python floats: for a 4 x 5 table that is faster than NumPy calls.
"""

from __future__ import annotations

import math
import operator
import random
from typing import TYPE_CHECKING, Any, ClassVar, Self

import msgspec

from protocol.catalogue import Catalogue, load_catalogue
from protocol.messages import LearnerTables
from services.learner.params import DEFAULT_PARAMS, LearnerParams, r_table
from services.learner.registry import REGISTRY, check_algorithm
from services.learner.scoring import INITIAL_STATE, N_STATES

if TYPE_CHECKING:
    import numpy as np

    from services.learner.table import ReadOnlyTable

#: ``random.Random.getstate()`` as JSON keeps it: (version, internal state, gauss_next)
RngState = tuple[int, list[int], float | None]


class Choice(msgspec.Struct, frozen=True):
    """What the learner chose. ``column`` is the column of its tables the step updates."""

    category: int
    action: str
    column: int
    rank: int  # 1, 2, 3: the rank picked (the bandits: 1, the best index); 0: a uniform pick


class Outcome(msgspec.Struct, frozen=True):
    """What one ``learn`` did."""

    step: int
    forgot: bool
    penalty_count: int


class LearnerState(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """All of a learner (``Learner.to_state``): what it was made with, where it is, and its tables.

    ``tables`` holds the algorithm's own numbers by name (FRAC and Q: "q" and "tau"; each
    algorithm's ``_TABLES`` lists them), as lists, so the state is plain JSON.
    """

    algorithm: str
    params: LearnerParams
    seed: int | None
    state: int
    step: int
    penalty_count: int
    rng: RngState
    tables: dict[str, Any]


class LearnerStateError(ValueError):
    """A state that does not fit this learner; the message names what is wrong."""


_default_catalogue: Catalogue | None = None


def catalogue_or_default(catalogue: Catalogue | None) -> Catalogue:
    """``catalogue``, or the packaged one (loaded once)."""
    global _default_catalogue
    if catalogue is not None:
        return catalogue
    if _default_catalogue is None:
        _default_catalogue = load_catalogue()
    return _default_catalogue


class Learner:
    """One policy, step by step: ``choose`` in S_t, then ``learn`` from the reward and S_{t+1}.

    What every algorithm shares: the seeded ``random.Random`` it draws from (the cycle saves and
    restores it), S_t, the step count, the count of consecutive penalties (forgetting, for those
    that ``forgets``), and ``to_state``/``from_state``. A subclass gives ``values`` (what it ranks),
    ``_pick`` (the column it takes), ``_choice`` (the action of a column), ``_update`` and
    ``_TABLES`` with ``_tables``/``_load_tables``.
    """

    algorithm: ClassVar[str]
    forgets: ClassVar[bool] = False
    #: the names in ``LearnerState.tables``
    _TABLES: ClassVar[tuple[str, ...]] = ()

    def __init__(
        self,
        catalogue: Catalogue | None = None,
        params: LearnerParams | None = None,
        seed: int | None = None,
    ) -> None:
        self.catalogue = catalogue_or_default(catalogue)
        self.params = params if params is not None else DEFAULT_PARAMS
        self.seed = seed
        self.rng = random.Random(seed)
        self.penalty_count = 0
        self.state = INITIAL_STATE
        self.step = 0

    # --- choose --------------------------------------------------------------------------
    def values(self, state: int) -> list[float]:
        """The values ``choose`` ranks in ``state``, one per column."""
        raise NotImplementedError

    def _pick(self, state: int) -> tuple[int, int]:
        """(column, rank) drawn with ``self.rng``."""
        raise NotImplementedError

    def _choice(self, column: int, rank: int) -> Choice:
        """The category's column: an action uniformly inside it (FRAC's randomizing process)."""
        members = self.catalogue.actions_in[column]
        index = members[self.rng.randrange(len(members))] if len(members) > 1 else members[0]
        return Choice(category=column, action=self.catalogue.actions[index].id, column=column, rank=rank)

    def choose(self, state: int | None = None) -> Choice:
        """Choose in ``state`` (default: the current state S_t)."""
        s = self.state if state is None else _check_state(state)
        return self._choice(*self._pick(s))

    # --- learn ---------------------------------------------------------------------------
    def _n_columns(self) -> int:
        return self.catalogue.n_categories

    def columns(self) -> tuple[str, ...]:
        """What each column of its tables is: a category (an action for those over all actions)."""
        return self.catalogue.categories

    def learn(self, state: int, choice: Choice, reward: float, next_state: int) -> Outcome:
        """One step: the algorithm's update, then forgetting. S_t becomes ``next_state``."""
        state = _check_state(state)
        next_state = _check_state(next_state)
        if not 0 <= choice.column < self._n_columns():
            raise ValueError(f"choice column {choice.column} is outside this {self.algorithm} table")
        self._update(state, choice, reward, next_state)
        forgot = False
        if reward < 0:
            self.penalty_count += 1
            if self.forgets and self.penalty_count >= self.params.t_f:
                self._forget()
                self.penalty_count = 0
                forgot = True
        else:
            self.penalty_count = 0
        self.state = next_state
        self.step += 1
        return Outcome(step=self.step, forgot=forgot, penalty_count=self.penalty_count)

    def _update(self, state: int, choice: Choice, reward: float, next_state: int) -> None:
        raise NotImplementedError

    def _forget(self) -> None:
        raise NotImplementedError

    # --- the whole state -----------------------------------------------------------------
    def to_state(self) -> LearnerState:
        """Everything needed to go on exactly where this learner is (plain data, a copy)."""
        version, internal, gauss = self.rng.getstate()
        return LearnerState(
            algorithm=self.algorithm,
            params=self.params,
            seed=self.seed,
            state=self.state,
            step=self.step,
            penalty_count=self.penalty_count,
            rng=(version, list(internal), gauss),
            tables=self._tables(),
        )

    @classmethod
    def from_state(cls, saved: LearnerState, catalogue: Catalogue | None = None) -> Self:
        """The learner ``saved`` describes; ``LearnerStateError`` names what does not fit."""
        if saved.algorithm != cls.algorithm:
            raise LearnerStateError(f"holds a {saved.algorithm!r} learner, not {cls.algorithm!r}")
        learner = cls(catalogue=catalogue, params=saved.params, seed=saved.seed)
        if set(saved.tables) != set(cls._TABLES):
            raise LearnerStateError(
                f"{cls.algorithm} tables are {sorted(saved.tables)}, expected {sorted(cls._TABLES)}"
            )
        if not 0 <= saved.state < N_STATES or saved.step < 0 or saved.penalty_count < 0:
            raise LearnerStateError("state, step or penalty count out of range")
        try:
            learner._load_tables(saved.tables)
        except (TypeError, ValueError) as exc:
            raise LearnerStateError(str(exc)) from None
        learner.state, learner.step, learner.penalty_count = saved.state, saved.step, saved.penalty_count
        version, internal, gauss = saved.rng
        try:
            learner.rng.setstate((version, tuple(internal), gauss))
        except (TypeError, ValueError) as exc:
            raise LearnerStateError(f"RNG state is damaged: {exc}") from None
        return learner

    def _tables(self) -> dict[str, Any]:
        return {}

    def shown(self, robot: str) -> LearnerTables:
        """What the console shows of this learner now (``learner/tables``): its columns and what it
        ranks in its state; a Q-learner its Q-table and R-values too."""
        return LearnerTables(
            robot=robot,
            algorithm=self.algorithm,
            step=self.step,
            state=self.state,
            columns=self.columns(),
            values=tuple(v if math.isfinite(v) else None for v in self.values(self.state)),
            **self._shown_tables(),
        )

    def _shown_tables(self) -> dict[str, Any]:
        return {}

    def _load_tables(self, tables: dict[str, Any]) -> None:
        """Take ``tables`` (the names are checked already); a bad shape or value raises ValueError."""


# --- the paper's two ---------------------------------------------------------------------
class TableLearner(Learner):
    """What both Q-learners share: the Q-table, top-3 selection, the update, the tau timers."""

    _TABLES = ("q", "tau")

    def __init__(
        self,
        catalogue: Catalogue | None = None,
        params: LearnerParams | None = None,
        seed: int | None = None,
    ) -> None:
        super().__init__(catalogue, params, seed)
        n = self._n_columns()
        if n < len(self.params.top_probabilities):
            raise ValueError(
                f"{self.algorithm} needs at least {len(self.params.top_probabilities)} choices to rank, "
                f"the catalogue {self.catalogue.source} gives {n}"
            )
        self._rows: list[list[float]] = [[0.0] * n for _ in range(N_STATES)]
        self._r_of_tau = r_table(self.params)
        self.tau: list[int] = [self._tau_cap()] * self.catalogue.n_categories
        cumulative, total = [], 0.0
        for p in self.params.top_probabilities:
            total += p
            cumulative.append(total)
        self._cumulative = tuple(cumulative)

    def _tau_cap(self) -> int:
        return len(self._r_of_tau) - 1

    @property
    def q(self) -> ReadOnlyTable:
        """The Q-table (states x columns), a read-only NumPy snapshot; set it with ``learner.q = table``."""
        from services.learner.table import read_only  # NumPy only when a table is asked for

        return read_only(self._rows, "`learner.q = table` (the whole table)")

    @q.setter
    def q(self, table: np.ndarray) -> None:
        import numpy as np

        table = np.asarray(table, dtype=float)
        if table.shape != (N_STATES, self._n_columns()):
            raise ValueError(f"Q-table shape {table.shape} != {(N_STATES, self._n_columns())}")
        self._rows = table.tolist()

    def r_value(self, category: int) -> float:
        """R(c, tau_c) of eq. 3 (``services.learner.params.r_value``)."""
        return self._r_of_tau[min(self.tau[category], self._tau_cap())]

    def values(self, state: int) -> list[float]:
        return list(self._rows[state])

    def _pick(self, state: int) -> tuple[int, int]:
        values = self.values(state)
        rng = self.rng
        u = rng.random()
        rank = next((r for r, threshold in enumerate(self._cumulative) if u < threshold), None)
        if rank is None:
            return rng.randrange(len(values)), 0
        target = sorted(values, reverse=True)[rank]
        # random tie-breaking: the element at a rank is uniform among the values tied there
        tied = [i for i, v in enumerate(values) if v == target]
        column = tied[0] if len(tied) == 1 else tied[rng.randrange(len(tied))]
        return column, rank + 1

    def _update(self, state: int, choice: Choice, reward: float, next_state: int) -> None:
        p = self.params
        row = self._rows[state]
        best_next = max(self._rows[next_state])
        row[choice.column] += p.alpha * (reward + p.gamma * best_next - row[choice.column])
        cap = self._tau_cap()
        tau = self.tau
        for c in range(len(tau)):
            if tau[c] < cap:
                tau[c] += 1
        tau[choice.category] = 0

    def _forget(self) -> None:
        self._rows = [[0.0] * self._n_columns() for _ in range(N_STATES)]

    def _tables(self) -> dict[str, Any]:
        return {"q": [list(row) for row in self._rows], "tau": list(self.tau)}

    def _shown_tables(self) -> dict[str, Any]:
        return {
            "q": tuple(tuple(row) for row in self._rows),
            "r": tuple(self.r_value(c) for c in range(self.catalogue.n_categories)),
        }

    def _load_tables(self, tables: dict[str, Any]) -> None:
        q, tau = tables["q"], tables["tau"]
        n_cols = self._n_columns()
        if len(q) != N_STATES or any(len(row) != n_cols for row in q):
            raise ValueError(f"Q-table is not {N_STATES} x {n_cols}")
        if len(tau) != len(self.tau) or any(not isinstance(t, int) or t < 0 for t in tau):
            raise ValueError(f"tau has {len(tau)} timers, expected {len(self.tau)} whole numbers >= 0")
        self._rows = [[float(v) for v in row] for row in q]
        self.tau = list(tau)


class FracQLearning(TableLearner):
    """FRAC-Q-learning: Q over categories, minus R-values for recency; random action in the category."""

    algorithm = "frac"
    forgets = True

    def values(self, state: int) -> list[float]:
        r, cap = self._r_of_tau, self._tau_cap()
        return [q - r[tau if tau < cap else cap] for q, tau in zip(self._rows[state], self.tau)]


class QLearning(TableLearner):
    """Traditional Q-learning over all actions (eq. 1); it never forgets and has no R-values."""

    algorithm = "q"
    forgets = False

    def _n_columns(self) -> int:
        return self.catalogue.n_actions

    def columns(self) -> tuple[str, ...]:
        return tuple(action.id for action in self.catalogue.actions)

    def _choice(self, column: int, rank: int) -> Choice:
        return _action_choice(self.catalogue, column, rank)


def _action_choice(catalogue: Catalogue, column: int, rank: int) -> Choice:
    """A column that is an action."""
    return Choice(category=catalogue.category_of[column], action=catalogue.actions[column].id, column=column, rank=rank)


# --- the baselines -----------------------------------------------------------------------
class RandomChoice(Learner):
    """An action uniformly among all; nothing is learned."""

    algorithm = "random"

    def _n_columns(self) -> int:
        return self.catalogue.n_actions

    def columns(self) -> tuple[str, ...]:
        return tuple(action.id for action in self.catalogue.actions)

    def values(self, state: int) -> list[float]:
        return [0.0] * self.catalogue.n_actions

    def _pick(self, state: int) -> tuple[int, int]:
        return self.rng.randrange(self.catalogue.n_actions), 0

    def _choice(self, column: int, rank: int) -> Choice:
        return _action_choice(self.catalogue, column, rank)

    def _update(self, state: int, choice: Choice, reward: float, next_state: int) -> None:
        pass


class CategoryBandit(Learner):
    """A bandit over categories (the state is not used), on the reward scaled to [0, 1]."""

    def __init__(
        self,
        catalogue: Catalogue | None = None,
        params: LearnerParams | None = None,
        seed: int | None = None,
    ) -> None:
        super().__init__(catalogue, params, seed)
        self.k = self.catalogue.n_categories
        rewards = self.params.rewards
        self._low, self._high = min(rewards), max(rewards)
        if not self._high > self._low:
            raise ValueError(f"{self.algorithm} scales rewards to [0, 1]: rewards {rewards} must not all be equal")

    def scaled(self, reward: float) -> float:
        return (reward - self._low) / (self._high - self._low)

    def _best(self, values: list[float]) -> int:
        """The largest value's column, ties broken uniformly."""
        best = max(values)
        tied = [i for i, v in enumerate(values) if v == best]
        return tied[0] if len(tied) == 1 else tied[self.rng.randrange(len(tied))]

    def _pick(self, state: int) -> tuple[int, int]:
        return self._best(self.values(state)), 1


def _floats(name: str, values: Any, length: int) -> list[float]:
    if len(values) != length:
        raise ValueError(f"{name} has {len(values)} values, expected {length}")
    return [float(v) for v in values]


class EpsilonGreedy(CategoryBandit):
    """Epsilon-greedy over categories on a recency-weighted mean reward (constant step size, so old
    rewards fade and a category that has started to bore loses its lead)."""

    algorithm = "egreedy"
    _TABLES = ("estimate",)

    def __init__(
        self,
        catalogue: Catalogue | None = None,
        params: LearnerParams | None = None,
        seed: int | None = None,
    ) -> None:
        super().__init__(catalogue, params, seed)
        self.estimate: list[float] = [0.5] * self.k

    def values(self, state: int) -> list[float]:
        return list(self.estimate)

    def _pick(self, state: int) -> tuple[int, int]:
        if self.rng.random() < self.params.epsilon:
            return self.rng.randrange(self.k), 0
        return self._best(self.estimate), 1

    def _update(self, state: int, choice: Choice, reward: float, next_state: int) -> None:
        c, old = choice.category, self.estimate[choice.category]
        self.estimate[c] = old + self.params.step_size * (self.scaled(reward) - old)

    def _tables(self) -> dict[str, Any]:
        return {"estimate": list(self.estimate)}

    def _load_tables(self, tables: dict[str, Any]) -> None:
        self.estimate = _floats("estimate", tables["estimate"], self.k)


class DiscountedUCB(CategoryBandit):
    """Discounted UCB (Garivier & Moulines 2011): every step the counts N_c and the reward sums
    S_c decay by ``discount`` before the chosen one gains 1 and its scaled reward; the index is
    S_c / N_c + 2 sqrt(xi log(max(sum N, 1)) / N_c), infinite for a category never counted."""

    algorithm = "ducb"
    _TABLES = ("counts", "sums")

    def __init__(
        self,
        catalogue: Catalogue | None = None,
        params: LearnerParams | None = None,
        seed: int | None = None,
    ) -> None:
        super().__init__(catalogue, params, seed)
        self.counts: list[float] = [0.0] * self.k
        self.sums: list[float] = [0.0] * self.k

    def values(self, state: int) -> list[float]:
        total = 0.0
        for n in self.counts:
            total += n
        log_total = math.log(max(total, 1.0))
        xi = self.params.xi
        return [
            s / n + 2.0 * math.sqrt(xi * log_total / n) if n > 1e-12 else math.inf
            for n, s in zip(self.counts, self.sums)
        ]

    def _update(self, state: int, choice: Choice, reward: float, next_state: int) -> None:
        d = self.params.discount
        self.counts = [n * d for n in self.counts]
        self.sums = [s * d for s in self.sums]
        self.counts[choice.category] += 1.0
        self.sums[choice.category] += self.scaled(reward)

    def _tables(self) -> dict[str, Any]:
        return {"counts": list(self.counts), "sums": list(self.sums)}

    def _load_tables(self, tables: dict[str, Any]) -> None:
        self.counts = _floats("counts", tables["counts"], self.k)
        self.sums = _floats("sums", tables["sums"], self.k)
        if any(n < 0 for n in self.counts):
            raise ValueError("counts must be >= 0")


class RecoveringUCB(CategoryBandit):
    """A tabular recovering bandit (after Pike-Burke & Grunewalder 2019): the mean scaled reward of
    a category is kept separately for each delay since it was last chosen (1, 2, ..., ``max_delay``
    or more), with a UCB bonus sqrt(2 log(t + 2) / n), so it learns how long each needs to recover."""

    algorithm = "recovering"
    _TABLES = ("delay", "counts", "sums")

    def __init__(
        self,
        catalogue: Catalogue | None = None,
        params: LearnerParams | None = None,
        seed: int | None = None,
    ) -> None:
        super().__init__(catalogue, params, seed)
        d = self.params.max_delay
        self.delay: list[int] = [d] * self.k  # never chosen: fully recovered
        self.counts: list[list[float]] = [[0.0] * d for _ in range(self.k)]
        self.sums: list[list[float]] = [[0.0] * d for _ in range(self.k)]

    def values(self, state: int) -> list[float]:
        log_t = math.log(self.step + 2)
        out = []
        for c, delay in enumerate(self.delay):
            n, s = self.counts[c][delay - 1], self.sums[c][delay - 1]
            out.append(s / n + math.sqrt(2.0 * log_t / n) if n > 0 else math.inf)
        return out

    def _update(self, state: int, choice: Choice, reward: float, next_state: int) -> None:
        c = choice.category
        bucket = self.delay[c] - 1
        self.counts[c][bucket] += 1.0
        self.sums[c][bucket] += self.scaled(reward)
        cap = self.params.max_delay
        self.delay = [min(d + 1, cap) for d in self.delay]
        self.delay[c] = 1

    def _tables(self) -> dict[str, Any]:
        return {
            "delay": list(self.delay),
            "counts": [list(r) for r in self.counts],
            "sums": [list(r) for r in self.sums],
        }

    def _load_tables(self, tables: dict[str, Any]) -> None:
        d = self.params.max_delay
        delay = tables["delay"]
        if len(delay) != self.k or any(not isinstance(x, int) or not 1 <= x <= d for x in delay):
            raise ValueError(f"delay has {len(delay)} values, expected {self.k} whole numbers 1..{d}")
        if len(tables["counts"]) != self.k or len(tables["sums"]) != self.k:
            raise ValueError(f"counts and sums need {self.k} rows")
        self.delay = list(delay)
        self.counts = [_floats("counts", row, d) for row in tables["counts"]]
        self.sums = [_floats("sums", row, d) for row in tables["sums"]]


def _registered() -> dict[str, type[Learner]]:
    """services/learner/registry.py's table with its classes (all defined in this module)."""
    loaded: dict[str, type[Learner]] = {}
    for name, entry in REGISTRY.items():
        module, _, class_name = entry.target.partition(":")
        kind = globals().get(class_name) if module == __name__ else None
        if not (isinstance(kind, type) and issubclass(kind, Learner) and kind.algorithm == name):
            raise ImportError(f"registry entry {name!r}: {entry.target} is not a Learner named {name!r}")
        loaded[name] = kind
    return loaded


#: the one registry (services/learner/registry.py): name -> per-step learner
ALGORITHMS: dict[str, type[Learner]] = _registered()


def algorithm_names() -> tuple[str, ...]:
    return tuple(ALGORITHMS)


def make_learner(
    algorithm: str, catalogue: Catalogue | None = None, params: LearnerParams | None = None, seed: int | None = None
) -> Learner:
    return ALGORITHMS[check_algorithm(algorithm)](catalogue=catalogue, params=params, seed=seed)


def learner_from_state(saved: LearnerState, catalogue: Catalogue | None = None) -> Learner:
    """``Learner.from_state`` of the algorithm ``saved`` names."""
    kind = ALGORITHMS.get(saved.algorithm)
    if kind is None:
        raise LearnerStateError(f"algorithm {saved.algorithm!r} is unknown; expected one of {', '.join(ALGORITHMS)}")
    return kind.from_state(saved, catalogue)


def _check_state(state: int) -> int:
    try:
        s = operator.index(state)
    except TypeError:
        raise ValueError(f"state {state!r} is not a whole number 0..{N_STATES - 1}") from None
    if not 0 <= s < N_STATES:
        raise ValueError(f"state {state!r} is outside 0..{N_STATES - 1}")
    return s
