"""N simulated persons at once, as NumPy arrays: the model of ``services.participant.person``, vectorized.

Every rule is the per-person model's, in the same floating-point order, so that fed the same random
draws a ``Population`` gives exactly the readings N ``SimulatedPerson`` objects give (a test checks
this draw by draw). What a person is made of:

- ``preferences`` [N, C]: enjoyment of each category when fresh.
- ``category_boredom`` [N, C] and ``action_boredom`` [N, A]: raised by each presentation by the
  per-person rates, multiplied by ``recovery`` every step, capped at 1.
- Readings: talk windows, distance and emotion drawn from the engagement exactly as ``respond`` does.

The person's rates may differ per participant (arrays of shape [N]); with scalars every participant
has the same ``PersonParams``.

The robot's scoring is applied through lookup tables built by calling the scoring functions of
``services.learner.scoring`` on every value a reading can take (talk comes in 3 s windows, distance
in tenths of a cm), so the rules live in one place.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from protocol.catalogue import Catalogue
from services.learner.scoring import EMOTION_SCORES, distance_score, state_from_score, talk_score
from services.participant.person import (
    BORED_WEIGHTS,
    DELIGHTED_WEIGHTS,
    EMOTIONS,
    TALK_WINDOW_SECONDS,
)
from services.participant.settings import PersonParams

#: emotion labels in the order of ``Readings.emotion`` indices
EMOTION_ORDER = EMOTIONS
_BORED_WEIGHTS = np.array(BORED_WEIGHTS)
_WEIGHT_SLOPE = np.array(DELIGHTED_WEIGHTS) - _BORED_WEIGHTS
#: ``SimulatedPerson`` draws preferences uniform in this range when none are given
PREFERENCE_RANGE = (0.15, 1.0)
#: the talk window noise of ``SimulatedPerson.respond`` (a standard deviation, in windows)
TALK_WINDOW_NOISE = 0.5


@dataclass(frozen=True, slots=True)
class Readings:
    """One step's responses of every participant (arrays of shape [N])."""

    talk_windows: npt.NDArray[np.int64]  # talk_seconds = windows * 3
    distance_tenths: npt.NDArray[np.int64]  # distance_cm = tenths / 10
    emotion: np.ndarray  # int index into EMOTION_ORDER
    engagement: np.ndarray  # after noise, clipped to [0, 1] (Response.engagement)
    freshness: np.ndarray  # (1 - category boredom) * (1 - action boredom) before this presentation

    @property
    def talk_seconds(self) -> npt.NDArray[np.floating[Any]]:
        return self.talk_windows * TALK_WINDOW_SECONDS

    @property
    def distance_cm(self) -> npt.NDArray[np.float64]:
        return self.distance_tenths / 10.0


class Scorer:
    """The robot's scoring as lookup tables: talk, distance and emotion scores, S_{t+1}, reward."""

    def __init__(self, params: PersonParams, rewards: tuple[float, ...]) -> None:
        windows = np.arange(params.max_talk_windows + 2)
        self.talk = np.array([talk_score(float(w) * TALK_WINDOW_SECONDS) for w in windows], dtype=np.int64)
        # far enough that every larger distance scores as the last entry (> 100 cm: -2)
        top_cm = max(params.far_cm, params.near_cm) + 10.0 * params.distance_noise_cm + 200.0
        self.distance = np.array([distance_score(t / 10.0) for t in range(int(top_cm * 10) + 1)], dtype=np.int64)
        self.emotion = np.array([EMOTION_SCORES[e] for e in EMOTION_ORDER], dtype=np.int64)
        self.lowest = int(self.talk.min() + self.distance.min() + self.emotion.min())
        highest = int(self.talk.max() + self.distance.max() + self.emotion.max())
        if distance_score(1e9) != self.distance[-1]:
            raise ValueError("the distance table must reach the farthest score band; extend it")
        self.state = np.array([state_from_score(s) for s in range(self.lowest, highest + 1)], dtype=np.int64)
        self.rewards = np.asarray(rewards, dtype=float)

    def score(self, readings: Readings) -> np.ndarray:
        tenths = np.minimum(readings.distance_tenths, len(self.distance) - 1)
        score: np.ndarray = self.talk[readings.talk_windows] + self.distance[tenths] + self.emotion[readings.emotion]
        return score

    def next_state(self, score: np.ndarray) -> np.ndarray:
        state: np.ndarray = self.state[score - self.lowest]
        return state

    def reward(self, next_state: np.ndarray) -> np.ndarray:
        reward: np.ndarray = self.rewards[next_state]
        return reward


def draw_preferences(
    rng: np.random.Generator, n: int, n_categories: int, bounds: tuple[float, float] = PREFERENCE_RANGE
) -> np.ndarray:
    """Preferences uniform in ``bounds`` per category (``SimulatedPerson`` draws from [0.15, 1])."""
    low, high = bounds
    return rng.uniform(low, high, size=(n, n_categories))


class Population:
    """N persons; ``respond`` advances everyone's boredom by one step."""

    def __init__(
        self,
        catalogue: Catalogue,
        preferences: np.ndarray,
        params: PersonParams | None = None,
        category_boredom: np.ndarray | float | None = None,
        action_boredom: np.ndarray | float | None = None,
        recovery: np.ndarray | float | None = None,
    ) -> None:
        self.catalogue = catalogue
        self.params = params if params is not None else PersonParams()
        preferences = np.asarray(preferences, dtype=float)
        if preferences.ndim != 2 or preferences.shape[1] != catalogue.n_categories:
            raise ValueError(f"preferences have shape {preferences.shape}; expected (N, {catalogue.n_categories})")
        if not ((preferences >= 0) & (preferences <= 1)).all():
            raise ValueError("preferences must lie in [0, 1]")
        self.n = len(preferences)
        self.preferences = preferences
        p = self.params
        self.category_rate = self._per_person("category_boredom", category_boredom, p.category_boredom)
        self.action_rate = self._per_person("action_boredom", action_boredom, p.action_boredom)
        self.recovery = self._per_person("recovery", recovery, p.recovery)
        self.category_boredom = np.zeros((self.n, catalogue.n_categories))
        self.action_boredom = np.zeros((self.n, catalogue.n_actions))
        self.category_of = np.asarray(catalogue.category_of, dtype=np.int64)
        self._rows = np.arange(self.n)

    def _per_person(self, name: str, value: np.ndarray | float | None, default: float) -> np.ndarray:
        """A rate as an [N, 1] column (broadcasts over categories and actions)."""
        array = (
            np.full(self.n, default, dtype=float)
            if value is None
            else np.broadcast_to(np.asarray(value, dtype=float), (self.n,))
        )
        if not ((array >= 0) & (array <= 1)).all():
            raise ValueError(f"{name} must lie in [0, 1] for every participant")
        return array.reshape(self.n, 1).copy()

    def respond(self, actions: np.ndarray, rng: np.random.Generator) -> Readings:
        """Everyone responds to their action; the draws come from ``rng``."""
        normals = rng.standard_normal((3, self.n))
        return self.respond_with(actions, normals[0], normals[1], normals[2], rng.random(self.n))

    def respond_with(
        self,
        actions: np.ndarray,
        z_engagement: np.ndarray,
        z_talk: np.ndarray,
        z_distance: np.ndarray,
        u_emotion: np.ndarray,
    ) -> Readings:
        """``respond`` with the random draws given: standard normals and uniforms in [0, 1), one each.

        ``SimulatedPerson.respond`` draws the same four in this order (gauss, gauss, gauss, random).
        """
        p, rows = self.params, self._rows
        categories = self.category_of[actions]
        category_fresh = 1 - self.category_boredom[rows, categories]
        action_fresh = 1 - self.action_boredom[rows, actions]
        freshness = category_fresh * action_fresh
        engagement = self.preferences[rows, categories] * category_fresh * action_fresh
        e = np.minimum(1.0, np.maximum(0.0, engagement + (0.0 + z_engagement * p.noise)))
        windows = np.rint(p.max_talk_windows * e + (0.0 + z_talk * TALK_WINDOW_NOISE))
        windows = np.maximum(0, np.minimum(p.max_talk_windows + 1, windows)).astype(np.int64)
        distance = p.far_cm - (p.far_cm - p.near_cm) * e + (0.0 + z_distance * p.distance_noise_cm)
        # round(d, 1) in tenths; the two differ only within an ulp of a half-tenth
        tenths = np.rint(np.maximum(2.0, distance) * 10.0).astype(np.int64)
        # emotions x participants; the running sum row by row, the additions itertools.accumulate makes
        cumulative = _BORED_WEIGHTS[:, None] + _WEIGHT_SLOPE[:, None] * e
        for k in range(1, len(cumulative)):
            cumulative[k] += cumulative[k - 1]
        # random.choices: bisect_right(cum_weights, random() * total, 0, n - 1)
        target = u_emotion * (cumulative[-1] + 0.0)
        emotion = np.count_nonzero(cumulative[:-1] <= target, axis=0)
        self._bore(categories, actions)
        return Readings(windows, tenths, emotion, e, freshness)

    def _bore(self, categories: np.ndarray, actions: np.ndarray) -> None:
        rows = self._rows
        self.category_boredom *= self.recovery
        self.action_boredom *= self.recovery
        self.category_boredom[rows, categories] = np.minimum(
            1.0, self.category_boredom[rows, categories] + self.category_rate[:, 0]
        )
        self.action_boredom[rows, actions] = np.minimum(
            1.0, self.action_boredom[rows, actions] + self.action_rate[:, 0]
        )
