"""What chooses the robot's action, for N participants at once: the paper's two learners and baselines.

Each policy here is the vectorized twin of the per-step learner of the same name in
``services.learner.algorithms.ALGORITHMS`` (services/learner/registry.py, the one registry; ``POLICIES`` has exactly its names, and
``tests/experiments/test_engine.py`` checks each pair agrees). Their settings are the learner's
``LearnerParams``.

``TableLearners`` is FRAC-Q-learning (``by_category=True``) or traditional Q-learning over the
arrays [N, 4, C] with the rules of ``services.learner.algorithms``, in the same floating-point order:
the same top-3 selection with random tie-breaking, the same update, R-values, tau timers and
forgetting. The baselines choose a category and then an action uniformly inside it (FRAC's
randomizing process), so they differ from FRAC only in how the category is chosen:

- ``random``: an action uniformly among all (no learning).
- ``egreedy``: epsilon-greedy over categories on a recency-weighted mean reward (constant step
  size, so old rewards fade and a category that has started to bore loses its lead).
- ``ducb``: discounted UCB (Garivier & Moulines 2011): counts and rewards decay by ``discount``
  every step, so the index follows a changing person.
- ``recovering``: a tabular "recovering bandit" (after Pike-Burke & Grunewalder 2019): the mean
  reward of a category is estimated separately for each delay since it was last chosen (1, 2, ...,
  ``max_delay`` or more), with a UCB bonus, so it learns how long each category needs to recover.

Every policy draws only from the ``numpy.random.Generator`` it is given.
"""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np
import numpy.typing as npt

from protocol.catalogue import Catalogue
from services.learner.registry import ALGORITHM_NAMES
from services.learner.params import DEFAULT_PARAMS, LearnerParams, r_table
from services.learner.scoring import INITIAL_STATE, N_STATES


class Policy:
    """N choosers. ``choose`` gives (category, action) arrays; ``learn`` takes what followed."""

    name: ClassVar[str]

    def __init__(
        self, n: int, catalogue: Catalogue, rng: np.random.Generator, params: LearnerParams = DEFAULT_PARAMS
    ) -> None:
        self.n = n
        self.params = params
        self.catalogue = catalogue
        self.rng = rng
        self.rows = np.arange(n)
        self.category_of = np.asarray(catalogue.category_of, dtype=np.int64)
        sizes = [len(m) for m in catalogue.actions_in]
        self.category_sizes = np.asarray(sizes, dtype=np.int64)
        self.members = np.zeros((catalogue.n_categories, max(sizes)), dtype=np.int64)
        for c, members in enumerate(catalogue.actions_in):
            self.members[c, : len(members)] = members
        self.forgot = np.zeros(n, dtype=bool)

    def choose(self) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def learn(self, category: np.ndarray, action: np.ndarray, reward: np.ndarray, next_state: np.ndarray) -> None:
        """``forgot`` tells afterwards which participants' learners forgot in this step."""

    def action_in(self, category: np.ndarray, u: np.ndarray) -> np.ndarray:
        """An action uniformly inside each category (u uniform in [0, 1))."""
        sizes = self.category_sizes[category]
        slot = np.minimum((u * sizes).astype(np.int64), sizes - 1)
        action: np.ndarray = self.members[category, slot]
        return action


def pick_ranked(
    values: np.ndarray,
    cumulative: np.ndarray,
    u_rank: np.ndarray,
    u_pick: np.ndarray,
    row_max: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The learner's selection for each row of ``values``: (column, rank), rank 0 the uniform pick.

    Rank k (1-based) with the probabilities behind ``cumulative``; the column is uniform among those
    holding the k-th largest value (``Learner._pick_column``); past the last threshold a uniform
    column. ``u_rank`` and ``u_pick`` are uniform in [0, 1). ``row_max``, if known, is each row's max.
    """
    n, width = values.shape
    top = len(cumulative)
    rank = np.searchsorted(cumulative, u_rank, side="right")  # 0..top-1, top: uniform
    target = values[:, 0].copy()  # uniform rows: any value of the row, so it has a tied cell
    first = rank == 0
    target[first] = (row_max if row_max is not None else values.max(axis=1))[first]
    deeper = np.flatnonzero((rank > 0) & (rank < top))
    if deeper.size:
        part = np.partition(values[deeper], width - top, axis=1)[:, width - top :]
        largest = np.sort(part, axis=1)  # ascending: the k-th largest is at top - 1 - k
        target[deeper] = largest[np.arange(deeper.size), top - 1 - rank[deeper]]
    tied = values == target[:, None]
    count = np.count_nonzero(tied, axis=1)
    nth = np.minimum((u_pick * count).astype(np.int64), count - 1)
    # the nth tied column of each row: positions of every tied cell in row order, row by row
    positions = np.flatnonzero(tied)
    starts = np.cumsum(count) - count
    column = positions[starts + nth] - np.arange(n) * width
    uniform = rank == top
    column[uniform] = np.minimum((u_pick[uniform] * width).astype(np.int64), width - 1)
    return column, np.where(uniform, 0, rank + 1)


class TableLearners(Policy):
    """FRAC-Q-learning or traditional Q-learning for N participants (``services.learner`` rules)."""

    name = "table"

    def __init__(
        self,
        n: int,
        catalogue: Catalogue,
        rng: np.random.Generator,
        params: LearnerParams | None = None,
        by_category: bool = True,
    ) -> None:
        super().__init__(n, catalogue, rng, params if params is not None else DEFAULT_PARAMS)
        self.by_category = by_category
        self.forgets = by_category
        width = catalogue.n_categories if by_category else catalogue.n_actions
        self.q = np.zeros((n, N_STATES, width))
        self.row_max = np.zeros((n, N_STATES))  # q.max(axis=2), kept up to date by learn
        self.r_of_tau = np.array(r_table(self.params))
        self.tau_cap = len(self.r_of_tau) - 1
        self.tau = np.full((n, catalogue.n_categories), self.tau_cap, dtype=np.int64)
        self.penalty_count = np.zeros(n, dtype=np.int64)
        self.state = np.full(n, INITIAL_STATE, dtype=np.int64)
        self.steps = 0
        # the same float sums as Learner._cumulative
        total, sums = 0.0, []
        for p in self.params.top_probabilities:
            total += p
            sums.append(total)
        self.cumulative = np.array(sums)
        self.last_rank = np.zeros(n, dtype=np.int64)

    def set_q(self, table: np.ndarray) -> None:
        """Give every participant's learner this Q-table ([4, width] or [N, 4, width])."""
        self.q[:] = table
        self.row_max[:] = self.q.max(axis=2)

    def r_values(self) -> np.ndarray:
        """R(c, tau_c) of eq. 3, [N, C] (``services.learner.params.r_value``)."""
        return self.r_of_tau[self.tau]

    def values(self) -> np.ndarray:
        """What ``choose`` ranks in each participant's current state, [N, width]."""
        rows = self.q[self.rows, self.state]
        return rows - self.r_values() if self.by_category else rows

    def choose(self) -> tuple[np.ndarray, np.ndarray]:
        u = self.rng.random((3, self.n))
        row_max = None if self.by_category else self.row_max[self.rows, self.state]
        column, self.last_rank = pick_ranked(self.values(), self.cumulative, u[0], u[1], row_max)
        if self.by_category:
            return column, self.action_in(column, u[2])
        return self.category_of[column], column

    def learn(self, category: np.ndarray, action: np.ndarray, reward: np.ndarray, next_state: np.ndarray) -> None:
        p, rows = self.params, self.rows
        column = category if self.by_category else action
        state = self.state
        best_next = self.row_max[rows, next_state]
        old = self.q[rows, state, column]
        new = old + p.alpha * (reward + p.gamma * best_next - old)
        self.q[rows, state, column] = new
        # the row's max: the new value if it is at least the old max; recomputed if the max itself fell
        current = self.row_max[rows, state]
        self.row_max[rows, state] = np.maximum(current, new)
        fell = np.flatnonzero((new < current) & (old == current))
        if fell.size:
            self.row_max[fell, state[fell]] = self.q[fell, state[fell]].max(axis=1)
        np.minimum(self.tau + 1, self.tau_cap, out=self.tau)
        self.tau[rows, category] = 0
        penalised = reward < 0
        self.penalty_count = np.where(penalised, self.penalty_count + 1, 0)
        if self.forgets:
            self.forgot = self.penalty_count >= p.t_f
            if self.forgot.any():
                self.q[self.forgot] = 0.0
                self.row_max[self.forgot] = 0.0
                self.penalty_count[self.forgot] = 0
        self.state = np.asarray(next_state, dtype=np.int64).copy()
        self.steps += 1


class FracLearners(TableLearners):
    name = "frac"

    def __init__(self, n: int, catalogue: Catalogue, rng: np.random.Generator, params: LearnerParams | None = None):
        super().__init__(n, catalogue, rng, params, by_category=True)


class QLearners(TableLearners):
    name = "q"

    def __init__(self, n: int, catalogue: Catalogue, rng: np.random.Generator, params: LearnerParams | None = None):
        super().__init__(n, catalogue, rng, params, by_category=False)


def argmax_random_ties(values: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Row-wise argmax, ties broken uniformly (u: [N, width] uniforms)."""
    best = values.max(axis=1, keepdims=True)
    chosen: np.ndarray = np.argmax(np.where(values == best, u, -1.0), axis=1)
    return chosen


class RandomChoice(Policy):
    name = "random"

    def choose(self) -> tuple[np.ndarray, np.ndarray]:
        n_actions = len(self.category_of)
        action = np.minimum((self.rng.random(self.n) * n_actions).astype(np.int64), n_actions - 1)
        return self.category_of[action], action


class _CategoryBandit(Policy):
    """Bandits over categories on the reward scaled to [0, 1]."""

    def __init__(
        self, n: int, catalogue: Catalogue, rng: np.random.Generator, params: LearnerParams = DEFAULT_PARAMS
    ) -> None:
        super().__init__(n, catalogue, rng, params)
        self.low, self.high = min(params.rewards), max(params.rewards)
        self.k = catalogue.n_categories
        self.t = 0

    def scaled(self, reward: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        return (reward - self.low) / (self.high - self.low)

    def index(self) -> np.ndarray:
        raise NotImplementedError

    def choose(self) -> tuple[np.ndarray, np.ndarray]:
        u = self.rng.random((self.n, self.k + 1))
        category = argmax_random_ties(self.index(), u[:, : self.k])
        return category, self.action_in(category, u[:, self.k])


class EpsilonGreedy(_CategoryBandit):
    name = "egreedy"

    def __init__(
        self, n: int, catalogue: Catalogue, rng: np.random.Generator, params: LearnerParams = DEFAULT_PARAMS
    ) -> None:
        super().__init__(n, catalogue, rng, params)
        self.epsilon, self.step_size = params.epsilon, params.step_size
        self.estimate = np.full((n, self.k), 0.5)

    def choose(self) -> tuple[np.ndarray, np.ndarray]:
        u = self.rng.random((self.n, self.k + 3))
        category = argmax_random_ties(self.estimate, u[:, : self.k])
        explore = u[:, self.k] < self.epsilon
        uniform = np.minimum((u[:, self.k + 1] * self.k).astype(np.int64), self.k - 1)
        category = np.where(explore, uniform, category)
        return category, self.action_in(category, u[:, self.k + 2])

    def learn(self, category: np.ndarray, action: np.ndarray, reward: np.ndarray, next_state: np.ndarray) -> None:
        rows = self.rows
        old = self.estimate[rows, category]
        self.estimate[rows, category] = old + self.step_size * (self.scaled(reward) - old)


class DiscountedUCB(_CategoryBandit):
    name = "ducb"

    def __init__(
        self, n: int, catalogue: Catalogue, rng: np.random.Generator, params: LearnerParams = DEFAULT_PARAMS
    ) -> None:
        super().__init__(n, catalogue, rng, params)
        self.discount, self.xi = params.discount, params.xi
        self.counts = np.zeros((n, self.k))
        self.sums = np.zeros((n, self.k))

    def index(self) -> np.ndarray:
        total = self.counts.sum(axis=1, keepdims=True)
        with np.errstate(divide="ignore", invalid="ignore"):
            mean = self.sums / self.counts
            bonus = 2.0 * np.sqrt(self.xi * np.log(np.maximum(total, 1.0)) / self.counts)
            index = mean + bonus
        return np.where(self.counts > 1e-12, index, np.inf)

    def learn(self, category: np.ndarray, action: np.ndarray, reward: np.ndarray, next_state: np.ndarray) -> None:
        self.counts *= self.discount
        self.sums *= self.discount
        self.counts[self.rows, category] += 1.0
        self.sums[self.rows, category] += self.scaled(reward)


class RecoveringUCB(_CategoryBandit):
    name = "recovering"

    def __init__(
        self, n: int, catalogue: Catalogue, rng: np.random.Generator, params: LearnerParams = DEFAULT_PARAMS
    ) -> None:
        super().__init__(n, catalogue, rng, params)
        max_delay = self.max_delay = params.max_delay
        self.delay = np.full((n, self.k), max_delay, dtype=np.int64)  # never chosen: fully recovered
        self.counts = np.zeros((n, self.k, max_delay))
        self.sums = np.zeros((n, self.k, max_delay))
        self._columns = np.arange(self.k)

    def index(self) -> np.ndarray:
        bucket = self.delay - 1
        counts = self.counts[self.rows[:, None], self._columns, bucket]
        sums = self.sums[self.rows[:, None], self._columns, bucket]
        with np.errstate(divide="ignore", invalid="ignore"):
            index = sums / counts + np.sqrt(2.0 * math.log(self.t + 2) / counts)
        return np.where(counts > 0, index, np.inf)

    def learn(self, category: np.ndarray, action: np.ndarray, reward: np.ndarray, next_state: np.ndarray) -> None:
        rows = self.rows
        bucket = self.delay[rows, category] - 1
        self.counts[rows, category, bucket] += 1.0
        self.sums[rows, category, bucket] += self.scaled(reward)
        np.minimum(self.delay + 1, self.max_delay, out=self.delay)
        self.delay[rows, category] = 1
        self.t += 1


#: the vectorized twin of each registered algorithm, by the same name
POLICIES: dict[str, type[Policy]] = {
    cls.name: cls for cls in (FracLearners, QLearners, RandomChoice, EpsilonGreedy, DiscountedUCB, RecoveringUCB)
}
if set(POLICIES) != set(ALGORITHM_NAMES):  # a new algorithm needs its twin here (docs/adding-an-algorithm.md)
    raise ImportError(f"vectorized policies {sorted(POLICIES)} != registered algorithms {sorted(ALGORITHM_NAMES)}")


def make_policy(
    name: str, n: int, catalogue: Catalogue, rng: np.random.Generator, params: LearnerParams | None = None
) -> Policy:
    try:
        kind = POLICIES[name]
    except KeyError:
        raise ValueError(f"unknown algorithm {name!r}; expected one of {', '.join(ALGORITHM_NAMES)}") from None
    return kind(n, catalogue, rng, params if params is not None else DEFAULT_PARAMS)
