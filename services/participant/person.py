"""A simulated person who likes some kinds of action more than others and gets bored.

Model (all parameters in ``PersonParams``):

- ``preferences[c]`` in [0, 1]: how much the person enjoys category ``c`` when fresh.
- Boredom: each presentation adds ``category_boredom`` to the boredom of its category and
  ``action_boredom`` to that of the action itself (the same action bores more). Every step all
  boredom decays by the factor ``recovery`` (rest restores). Boredom is capped at 1.
- Engagement ``e = preference * (1 - category boredom) * (1 - action boredom)``, plus Gaussian
  ``noise``, clipped to [0, 1].
- Readings, the raw values the robot's sensors report:
  talk: ``round(max_talk_windows * e + noise)`` windows of 3 s (the audio service measures in
  3 s windows); distance: ``far_cm - (far_cm - near_cm) * e`` plus noise, in cm; emotion: drawn
  from a distribution that moves from sad/no face through neutral to surprise/happy as ``e`` grows.
"""

from __future__ import annotations

import random

import msgspec

from protocol.catalogue import Catalogue
from protocol.messages import Emotion
from services.participant.settings import PersonParams

TALK_WINDOW_SECONDS = 3.0


class Response(msgspec.Struct, frozen=True):
    """One response: what the sensors read, and the engagement behind it (for analysis only)."""

    talk_seconds: float
    distance_cm: float
    emotion: Emotion
    engagement: float


#: the emotions a simulated person shows, and their weights at engagement 0 (``BORED_WEIGHTS``) and
#: 1 (``DELIGHTED_WEIGHTS``), interpolated in between (``services/experiments/population.py`` uses them too)
EMOTIONS: tuple[Emotion, ...] = (
    Emotion.ANGRY,
    Emotion.SAD,
    Emotion.FEAR,
    Emotion.DISGUST,
    Emotion.NO_FACE,
    Emotion.NEUTRAL,
    Emotion.SURPRISE,
    Emotion.HAPPY,
)
BORED_WEIGHTS: tuple[float, ...] = (0.05, 0.20, 0.02, 0.18, 0.25, 0.30, 0.00, 0.00)
DELIGHTED_WEIGHTS: tuple[float, ...] = (0.00, 0.00, 0.00, 0.00, 0.02, 0.13, 0.25, 0.60)


class SimulatedPerson:
    """Seeded person model; ``respond`` advances its boredom by one step."""

    def __init__(self, catalogue: Catalogue, seed: int | None = None, params: PersonParams | None = None) -> None:
        self.catalogue = catalogue
        self.params = params if params is not None else PersonParams()
        self.rng = random.Random(seed)
        n = catalogue.n_categories
        if self.params.preferences is None:
            self.preferences = tuple(self.rng.uniform(0.15, 1.0) for _ in range(n))
        elif len(self.params.preferences) != n:
            raise ValueError(f"preferences has {len(self.params.preferences)} values, the catalogue {n} categories")
        else:
            self.preferences = tuple(self.params.preferences)
        self.category_boredom = [0.0] * n
        self.action_boredom = [0.0] * catalogue.n_actions

    def engagement(self, action_id: str) -> float:
        """Engagement without noise, before this presentation's boredom."""
        index = self.catalogue.index_of[action_id]
        category = self.catalogue.category_of[index]
        return self.preferences[category] * (1 - self.category_boredom[category]) * (1 - self.action_boredom[index])

    def respond(self, action_id: str) -> Response:
        p, rng = self.params, self.rng
        index = self.catalogue.index_of[action_id]
        category = self.catalogue.category_of[index]
        e = min(1.0, max(0.0, self.engagement(action_id) + rng.gauss(0.0, p.noise)))
        windows = max(0, min(p.max_talk_windows + 1, round(p.max_talk_windows * e + rng.gauss(0.0, 0.5))))
        distance = p.far_cm - (p.far_cm - p.near_cm) * e + rng.gauss(0.0, p.distance_noise_cm)
        weights = [b + (d - b) * e for b, d in zip(BORED_WEIGHTS, DELIGHTED_WEIGHTS)]
        emotion = rng.choices(EMOTIONS, weights=weights)[0]
        self._bore(category, index)
        return Response(
            talk_seconds=windows * TALK_WINDOW_SECONDS,
            distance_cm=round(max(2.0, distance), 1),
            emotion=emotion,
            engagement=e,
        )

    def rest(self, steps: int = 1) -> None:
        """Time passes with no action: boredom fades."""
        factor = self.params.recovery**steps
        self.category_boredom = [b * factor for b in self.category_boredom]
        self.action_boredom = [b * factor for b in self.action_boredom]

    def _bore(self, category: int, index: int) -> None:
        self.rest(1)
        p = self.params
        self.category_boredom[category] = min(1.0, self.category_boredom[category] + p.category_boredom)
        self.action_boredom[index] = min(1.0, self.action_boredom[index] + p.action_boredom)
