"""Baselines: hand-computed indices and updates, and that each finds a clearly best category."""

import math

import numpy as np
import pytest

from protocol.catalogue import load_catalogue
from services.experiments.policies import DiscountedUCB, EpsilonGreedy, RandomChoice, RecoveringUCB, make_policy
from services.experiments.population import Population, Scorer
from services.learner.params import LearnerParams
from services.experiments.virtual import (
    VirtualConfig,
    answer_questionnaire,
    run_virtual,
)
from services.participant.person import PersonParams

CATALOGUE = load_catalogue()
REWARDS = (-10.0, -5.0, 5.0, 10.0)


def test_discounted_ucb_index_by_hand():
    bandit = DiscountedUCB(1, CATALOGUE, np.random.default_rng(0), LearnerParams(discount=0.5, xi=0.5))
    bandit.learn(np.array([0]), np.array([0]), np.array([10.0]), np.array([3]))  # scaled 1.0
    bandit.learn(np.array([1]), np.array([3]), np.array([-10.0]), np.array([0]))  # scaled 0.0
    # counts: c0 = 0.5, c1 = 1; sums: c0 = 0.5, c1 = 0; total 1.5
    assert bandit.counts[0, :2].tolist() == [0.5, 1.0]
    index = bandit.index()[0]
    assert index[0] == pytest.approx(1.0 + 2 * math.sqrt(0.5 * math.log(1.5) / 0.5))
    assert index[1] == pytest.approx(0.0 + 2 * math.sqrt(0.5 * math.log(1.5) / 1.0))
    assert np.isinf(index[2:]).all()  # never tried: chosen first
    category, _ = bandit.choose()
    assert category[0] in (2, 3, 4)


def test_epsilon_greedy_recency_weighted_update_by_hand():
    bandit = EpsilonGreedy(1, CATALOGUE, np.random.default_rng(0), LearnerParams(epsilon=0.0, step_size=0.3))
    bandit.learn(np.array([2]), np.array([10]), np.array([5.0]), np.array([2]))  # scaled 0.75
    assert bandit.estimate[0, 2] == pytest.approx(0.5 + 0.3 * 0.25)
    bandit.learn(np.array([2]), np.array([10]), np.array([-10.0]), np.array([0]))
    assert bandit.estimate[0, 2] == pytest.approx(0.575 + 0.3 * (0.0 - 0.575))
    assert bandit.choose()[0][0] in (0, 1, 3, 4)  # greedy: the untouched 0.5 beat 0.4025


def test_recovering_ucb_keeps_a_mean_per_delay():
    bandit = RecoveringUCB(1, CATALOGUE, np.random.default_rng(0), LearnerParams(max_delay=3))
    one = np.array([1])
    bandit.learn(one, one, np.array([10.0]), one)  # category 1 at delay 3 (never chosen): 1.0
    bandit.learn(one, one, np.array([-10.0]), one)  # again at once, delay 1: 0.0
    bandit.learn(np.array([0]), one, np.array([-5.0]), one)  # category 0 at delay 3: 0.25
    assert bandit.counts[0, 1].tolist() == [1.0, 0.0, 1.0]
    assert bandit.sums[0, 1].tolist() == [0.0, 0.0, 1.0]
    assert bandit.delay[0].tolist() == [1, 2, 3, 3, 3]
    index = bandit.index()[0]
    assert np.isinf(index).all()  # category 0 at delay 1 and category 1 at delay 2 were never seen
    bandit.delay[0] = [3, 1, 3, 3, 3]
    index = bandit.index()[0]
    bonus = math.sqrt(2 * math.log(3 + 2) / 1.0)  # t = 3 steps so far
    assert index[0] == pytest.approx(0.25 + bonus)
    assert index[1] == pytest.approx(0.0 + bonus)
    assert np.isinf(index[2:]).all()


def test_random_choice_is_uniform_over_actions():
    policy = RandomChoice(90_000, CATALOGUE, np.random.default_rng(1))
    category, action = policy.choose()
    counts = np.bincount(action, minlength=45)
    assert counts.min() > 1700 and counts.max() < 2300
    assert np.array_equal(category, np.asarray(CATALOGUE.category_of)[action])


@pytest.mark.parametrize("name", ["egreedy", "ducb", "recovering", "frac", "q"])
def test_learning_policies_find_the_only_liked_category(name):
    """No boredom, one category liked (1.0), the others disliked (0.15): it ends up chosen most."""
    n, steps = 200, 150
    preferences = np.tile([0.15, 0.15, 0.15, 1.0, 0.15], (n, 1))
    person = PersonParams(category_boredom=0.0, action_boredom=0.0)
    population = Population(CATALOGUE, preferences, person)
    scorer = Scorer(person, REWARDS)
    policy = make_policy(name, n, CATALOGUE, np.random.default_rng(2))
    rng = np.random.default_rng(3)
    late = []
    for step in range(steps):
        category, action = policy.choose()
        readings = population.respond(action, rng)
        next_state = scorer.next_state(scorer.score(readings))
        policy.learn(category, action, scorer.reward(next_state), next_state)
        if step >= steps - 50:
            late.append(category == 3)
    share = np.mean(late)
    # chance is 0.2. FRAC's R-values push it off the favourite every other step or so, by design;
    # D-UCB (discount 0.9) and the recovering bandit (a mean per delay) keep exploring, which pays off against boredom
    assert share > {"frac": 0.3, "ducb": 0.3, "recovering": 0.4}.get(name, 0.6), share


def test_questionnaire_answers_by_hand():
    preferences = np.array([[0.2, 0.8, 0.5, 0.4, 0.1], [1.0, 0.1, 0.1, 0.1, 0.1]])
    noise = np.array([[0.0, 0.4], [0.0, -0.4]])
    interest, hardness = answer_questionnaire(np.array([0.4, 0.9]), np.array([0.25, 1.0]), preferences, noise)
    # interest: 6 * 0.4 / 0.8 - 3 = 0; 6 * 0.9 / 1.0 - 3 + 0.4 = 2.8 -> 3
    # hardness: 6 * 0.25 - 3 = -1.5 -> -2 (half to even); 6 - 3 - 0.4 = 2.6 -> 3
    assert interest.tolist() == [0, 3]
    assert hardness.tolist() == [-2, 3]


def test_virtual_runs_repeat_exactly_and_algorithms_do_not_disturb_each_other():
    config = VirtualConfig(participants=50, steps=40, algorithms=("frac", "ducb"), seed=9)
    first, second = run_virtual(config), run_virtual(config)
    alone = run_virtual(VirtualConfig(participants=50, steps=40, algorithms=("frac",), seed=9))
    other = run_virtual(VirtualConfig(participants=50, steps=40, algorithms=("frac",), seed=10))
    for name in ("frac", "ducb"):
        assert np.array_equal(first.runs[name].mean_engagement, second.runs[name].mean_engagement)
        assert np.array_equal(first.runs[name].interest, second.runs[name].interest)
    assert np.array_equal(first.runs["frac"].mean_engagement, alone.runs["frac"].mean_engagement)
    assert not np.array_equal(first.runs["frac"].mean_engagement, other.runs["frac"].mean_engagement)


def test_virtual_result_summaries_are_consistent():
    config = VirtualConfig(participants=300, steps=60, algorithms=("frac", "q", "random"), seed=1)
    result = run_virtual(config)
    for run in result.runs.values():
        # per-step means and per-participant means are the two marginals of the same engagement table
        assert run.engagement_mean.mean() == pytest.approx(run.mean_engagement.mean())
        assert set(np.unique(run.interest)) <= set(range(-3, 4))
        low, high = result.engagement_band(run.name)
        assert np.all(low < run.engagement_mean) and np.all(run.engagement_mean < high)
    pairs = result.comparisons()
    assert len(pairs) == 3 * 3
    a, b, metric, test = pairs[0]
    assert (a, b, metric) == ("frac", "q", "interest")
    assert test.mean_a == pytest.approx(result.runs["frac"].interest.mean())


def test_bad_virtual_configs_are_named():
    with pytest.raises(ValueError, match="'sarsa'"):
        VirtualConfig(algorithms=("frac", "sarsa"))
    with pytest.raises(ValueError, match="participants = 1"):
        VirtualConfig(participants=1)


def test_given_preferences_are_every_participants():
    config = VirtualConfig(
        participants=4, steps=2, algorithms=("random",), person=PersonParams(preferences=(0.1, 0.2, 0.3, 0.4, 0.5))
    )
    result = run_virtual(config)
    assert result.preferences.tolist() == [[0.1, 0.2, 0.3, 0.4, 0.5]] * 4
    with pytest.raises(ValueError, match="3 values, the catalogue 5 categories"):
        run_virtual(VirtualConfig(participants=2, steps=1, person=PersonParams(preferences=(0.1, 0.2, 0.3))))
