"""Virtual experiments: N simulated participants meet each algorithm; all advance together in arrays.

Design (the defaults; all in ``VirtualConfig``):

- The same N persons meet every algorithm, each time fresh (no boredom carried over): a
  within-participant design like the paper's. Preferences are drawn as ``SimulatedPerson`` draws them;
  with ``vary_boredom`` each person also gets their own boredom rates (``BOREDOM_RANGES``).
- Seeds: one master ``seed``. The population comes from ``SeedSequence([seed, 0])``; the persons'
  response noise and questionnaire noise from ``[seed, 2]`` and ``[seed, 3]``, the same for every
  algorithm (common random numbers); each algorithm's own draws from ``[seed, 1, crc32(name)]``, so
  adding an algorithm changes no other's results. The same config gives the same numbers.
- The questionnaire (``answer_questionnaire``): after a session the person answers the paper's two
  7-point questions from what they lived through:
  interest = round(6 * mean engagement / best preference - 3 + noise), the share of the best fresh
  experience they had; boredom hardness = round(6 * mean freshness - 3 + noise), freshness being
  (1 - category boredom) * (1 - action boredom) of each presentation: +3 when nothing presented had
  worn off, -3 when everything had. Both are clipped to -3..+3; noise is normal with SD
  ``answer_noise`` (default 0.5), the person's uncertainty when putting a feeling on a scale.
"""

from __future__ import annotations

import itertools
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field

import msgspec
import numpy as np

from protocol.catalogue import Catalogue, load_catalogue
from services.experiments.policies import POLICIES, Policy, TableLearners, make_policy
from services.experiments.population import PREFERENCE_RANGE, Population, Readings, Scorer, draw_preferences
from services.experiments.stats import Welch, mean_interval, welch
from services.learner.params import DEFAULT_PARAMS, LearnerParams
from services.learner.registry import ALGORITHM_NAMES, REGISTRY
from services.participant.settings import PersonParams

#: per-person boredom rates, uniform in these ranges, with ``vary_boredom``
BOREDOM_RANGES: dict[str, tuple[float, float]] = {
    "category_boredom": (0.15, 0.35),
    "action_boredom": (0.30, 0.60),
    "recovery": (0.70, 0.90),
}
DEFAULT_ALGORITHMS: tuple[str, ...] = ALGORITHM_NAMES
QUESTIONS: tuple[str, ...] = ("interest", "boredom_hardness")


class VirtualConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    participants: int = 1000
    steps: int = 300
    algorithms: tuple[str, ...] = DEFAULT_ALGORITHMS
    seed: int = 0
    vary_boredom: bool = True
    answer_noise: float = 0.5
    learner: LearnerParams = DEFAULT_PARAMS
    person: PersonParams = PersonParams()
    #: preferences are drawn uniform in this range (``SimulatedPerson``'s own is the default)
    preference_range: tuple[float, float] = PREFERENCE_RANGE

    def __post_init__(self) -> None:
        if self.participants < 2:
            raise ValueError(f"participants = {self.participants}: a virtual experiment needs at least 2")
        if self.steps < 1:
            raise ValueError(f"steps = {self.steps}: a session needs at least 1 step")
        if not self.algorithms:
            raise ValueError("no algorithms to run")
        unknown = [a for a in self.algorithms if a not in POLICIES]
        if unknown:
            raise ValueError(f"unknown algorithm(s) {unknown}; expected some of {', '.join(POLICIES)}")
        if len(set(self.algorithms)) != len(self.algorithms):
            raise ValueError(f"algorithms repeat: {list(self.algorithms)}")
        if self.answer_noise < 0:
            raise ValueError(f"answer_noise = {self.answer_noise} must be 0 or more")
        low, high = self.preference_range
        if not 0 <= low <= high <= 1:
            raise ValueError(f"preference_range = {list(self.preference_range)} must be 0 <= low <= high <= 1")


@dataclass
class Trace:
    """Every step of every participant, [steps, N] arrays (kept on request: tests, small runs)."""

    state: list[np.ndarray] = field(default_factory=list)
    category: list[np.ndarray] = field(default_factory=list)
    action: list[np.ndarray] = field(default_factory=list)
    readings: list[Readings] = field(default_factory=list)
    next_state: list[np.ndarray] = field(default_factory=list)
    reward: list[np.ndarray] = field(default_factory=list)
    forgot: list[np.ndarray] = field(default_factory=list)


@dataclass
class AlgorithmRun:
    name: str
    description: str
    seconds: float
    engagement_mean: np.ndarray  # [steps], over participants
    engagement_sd: np.ndarray
    reward_mean: np.ndarray
    talk_score_mean: np.ndarray
    mean_engagement: np.ndarray  # [N], over the session
    mean_freshness: np.ndarray
    mean_reward: np.ndarray
    forgets: np.ndarray
    interest: np.ndarray  # [N] int, -3..+3
    boredom_hardness: np.ndarray
    trace: Trace | None = None

    def answers(self, question: str) -> np.ndarray:
        return {"interest": self.interest, "boredom_hardness": self.boredom_hardness}[question]


@dataclass
class VirtualResult:
    config: VirtualConfig
    preferences: np.ndarray
    rates: dict[str, np.ndarray]
    runs: dict[str, AlgorithmRun]

    def engagement_band(self, name: str, level: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
        run = self.runs[name]
        return mean_interval(run.engagement_mean, run.engagement_sd, self.config.participants, level)

    def comparisons(
        self, metrics: tuple[str, ...] = QUESTIONS + ("mean_engagement",)
    ) -> list[tuple[str, str, str, Welch]]:
        """Welch's test for every pair of algorithms and every metric: (a, b, metric, result)."""
        out = []
        for a, b in itertools.combinations(self.config.algorithms, 2):
            for metric in metrics:
                out.append((a, b, metric, welch(getattr(self.runs[a], metric), getattr(self.runs[b], metric))))
        return out


def seed_sequence(seed: int, *key: int) -> np.random.SeedSequence:
    return np.random.SeedSequence([seed, *key])


def algorithm_key(name: str) -> int:
    return zlib.crc32(name.encode())


def draw_population(config: VirtualConfig, catalogue: Catalogue) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    rng = np.random.default_rng(seed_sequence(config.seed, 0))
    preferences = draw_preferences(rng, config.participants, catalogue.n_categories, config.preference_range)
    if config.person.preferences is not None:  # every participant with the preferences given
        if len(config.person.preferences) != catalogue.n_categories:
            raise ValueError(
                f"person.preferences has {len(config.person.preferences)} values, "
                f"the catalogue {catalogue.n_categories} categories"
            )
        preferences = np.tile(np.asarray(config.person.preferences, dtype=float), (config.participants, 1))
    p = config.person
    rates = {name: np.full(config.participants, getattr(p, name)) for name in BOREDOM_RANGES}
    if config.vary_boredom:
        for name, (low, high) in BOREDOM_RANGES.items():
            rates[name] = rng.uniform(low, high, config.participants)
    return preferences, rates


def answer_questionnaire(
    mean_engagement: np.ndarray,
    mean_freshness: np.ndarray,
    preferences: np.ndarray,
    noise: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """(interest, boredom hardness) -3..+3 from the session (module docstring); noise [2, N] already scaled."""
    best = np.maximum(preferences.max(axis=1), 1e-9)
    interest = np.rint(6.0 * np.minimum(mean_engagement / best, 1.0) - 3.0 + noise[0])
    hardness = np.rint(6.0 * mean_freshness - 3.0 + noise[1])
    return np.clip(interest, -3, 3).astype(np.int64), np.clip(hardness, -3, 3).astype(np.int64)


def run_algorithm(
    name: str,
    config: VirtualConfig,
    catalogue: Catalogue,
    preferences: np.ndarray,
    rates: dict[str, np.ndarray],
    keep_trace: bool = False,
    on_step: Callable[[int], None] | None = None,
    policy: Policy | None = None,
) -> AlgorithmRun:
    """One algorithm's sessions with every participant, all in step."""
    n, steps = config.participants, config.steps
    if policy is None:
        policy = make_policy(
            name,
            n,
            catalogue,
            np.random.default_rng(seed_sequence(config.seed, 1, algorithm_key(name))),
            config.learner,
        )
    population = Population(catalogue, preferences, config.person, **rates)
    scorer = Scorer(config.person, config.learner.rewards)
    person_rng = np.random.default_rng(seed_sequence(config.seed, 2))
    answer_rng = np.random.default_rng(seed_sequence(config.seed, 3))
    engagement_mean, engagement_sd = np.empty(steps), np.empty(steps)
    reward_mean, talk_mean = np.empty(steps), np.empty(steps)
    sum_engagement, sum_freshness, sum_reward = np.zeros(n), np.zeros(n), np.zeros(n)
    forgets = np.zeros(n, dtype=np.int64)
    trace = Trace() if keep_trace else None
    started = time.perf_counter()
    for step in range(steps):
        category, action = policy.choose()
        state = policy.state.copy() if keep_trace and isinstance(policy, TableLearners) else None
        readings = population.respond(action, person_rng)
        next_state = scorer.next_state(scorer.score(readings))
        reward = scorer.reward(next_state)
        policy.learn(category, action, reward, next_state)
        forgets += policy.forgot
        e = readings.engagement
        engagement_mean[step] = e.mean()
        engagement_sd[step] = e.std(ddof=1)
        reward_mean[step] = reward.mean()
        talk_mean[step] = scorer.talk[readings.talk_windows].mean()
        sum_engagement += e
        sum_freshness += readings.freshness
        sum_reward += reward
        if trace is not None:
            trace.state.append(state if state is not None else np.full(n, -1))
            trace.category.append(category)
            trace.action.append(action)
            trace.readings.append(readings)
            trace.next_state.append(next_state)
            trace.reward.append(reward)
            trace.forgot.append(policy.forgot.copy())
        if on_step is not None:
            on_step(step + 1)
    mean_engagement, mean_freshness = sum_engagement / steps, sum_freshness / steps
    noise = answer_rng.standard_normal((2, n)) * config.answer_noise
    interest, hardness = answer_questionnaire(mean_engagement, mean_freshness, preferences, noise)
    return AlgorithmRun(
        name=name,
        description=REGISTRY[name].description,
        seconds=time.perf_counter() - started,
        engagement_mean=engagement_mean,
        engagement_sd=engagement_sd,
        reward_mean=reward_mean,
        talk_score_mean=talk_mean,
        mean_engagement=mean_engagement,
        mean_freshness=mean_freshness,
        mean_reward=sum_reward / steps,
        forgets=forgets,
        interest=interest,
        boredom_hardness=hardness,
        trace=trace,
    )


def run_virtual(
    config: VirtualConfig,
    catalogue: Catalogue | None = None,
    keep_trace: bool = False,
    on_step: Callable[[str, int], None] | None = None,
) -> VirtualResult:
    catalogue = catalogue or load_catalogue()
    preferences, rates = draw_population(config, catalogue)
    runs = {}
    for name in config.algorithms:
        callback = None if on_step is None else (lambda step, name=name: on_step(name, step))
        runs[name] = run_algorithm(name, config, catalogue, preferences, rates, keep_trace, callback)
    return VirtualResult(config=config, preferences=preferences, rates=rates, runs=runs)
