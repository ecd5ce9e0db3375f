"""The simulated person: preferences, boredom by category and (more) by action, recovery with rest."""

import pytest

from protocol.catalogue import load_catalogue
from services.learner.scoring import total_score
from services.participant.person import SimulatedPerson
from services.participant.settings import PersonParams

CATALOGUE = load_catalogue()
PREFS = (1.0, 0.2, 0.6, 0.4, 0.8)


def person(seed=0, **overrides):
    return SimulatedPerson(CATALOGUE, seed=seed, params=PersonParams(preferences=PREFS, **overrides))


def test_engagement_hand_computed():
    p = person(category_boredom=0.25, action_boredom=0.45, recovery=0.8)
    assert p.engagement("dance_wave_right") == pytest.approx(1.0)
    p.respond("dance_wave_right")
    # category boredom 0.25, action boredom 0.45
    assert p.engagement("dance_wave_right") == pytest.approx(1.0 * 0.75 * 0.55)
    assert p.engagement("dance_wave_left") == pytest.approx(1.0 * 0.75)
    p.respond("ask_hobby")  # another category: dancing's boredom decays by 0.8
    assert p.engagement("dance_wave_right") == pytest.approx((1 - 0.2) * (1 - 0.36))
    assert p.engagement("ask_hobby") == pytest.approx(0.6 * 0.75 * 0.55)


def test_rest_restores():
    p = person()
    for _ in range(5):
        p.respond("joke_owl")
    bored = p.engagement("joke_owl")
    p.rest(30)
    assert bored < 0.2 < 0.79 < p.engagement("joke_owl") <= 0.8


def test_repeating_an_action_bores_more_than_its_category():
    def mean_score(actions, seed):
        p = person(seed=seed)
        scores = []
        for action in actions:
            r = p.respond(action)
            scores.append(total_score(r.talk_seconds, r.distance_cm, r.emotion))
        return sum(scores[5:]) / len(scores[5:])

    jokes = [CATALOGUE.actions[i].id for i in CATALOGUE.actions_in[4]]
    same_action = [jokes[0]] * 40
    same_category = [jokes[i % len(jokes)] for i in range(40)]
    varied = [CATALOGUE.actions[CATALOGUE.actions_in[c][0]].id for c in (0, 4, 2, 0, 4, 3) * 7][:40]
    seeds = range(20)
    action = sum(mean_score(same_action, s) for s in seeds)
    category = sum(mean_score(same_category, s) for s in seeds)
    mixed = sum(mean_score(varied, s) for s in seeds)
    assert action < category < mixed


def test_preferences_show_in_the_readings():
    liked, disliked = [], []
    for seed in range(30):
        p = person(seed=seed)
        liked.append(p.respond("dance_wave_both"))
        disliked.append(p.respond("greet_hello"))
    assert sum(r.talk_seconds for r in liked) > sum(r.talk_seconds for r in disliked)
    assert sum(r.distance_cm for r in liked) < sum(r.distance_cm for r in disliked)


def test_readings_are_what_sensors_report():
    p = SimulatedPerson(CATALOGUE, seed=4)
    for action in CATALOGUE.actions:
        r = p.respond(action.id)
        assert r.talk_seconds % 3 == 0 and 0 <= r.talk_seconds <= 15  # measured in 3 s windows
        assert r.distance_cm > 0
        assert 0 <= r.engagement <= 1


def test_seeded():
    a, b = SimulatedPerson(CATALOGUE, seed=7), SimulatedPerson(CATALOGUE, seed=7)
    assert a.preferences == b.preferences
    assert [a.respond("joke_owl") for _ in range(20)] == [b.respond("joke_owl") for _ in range(20)]


def test_wrong_number_of_preferences_is_named():
    with pytest.raises(ValueError, match="preferences has 2 values, the catalogue 5 categories"):
        SimulatedPerson(CATALOGUE, params=PersonParams(preferences=(0.5, 0.5)))
