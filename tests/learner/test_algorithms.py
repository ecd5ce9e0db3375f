"""The algorithms against hand-computed values and the paper's selection rule."""

import math

import numpy as np
import pytest
from scipy import stats

from protocol.catalogue import load_catalogue
from protocol.codec import decode_checked, encode
from protocol.messages import LearnerTables
from services.learner.algorithms import ALGORITHMS, Choice, FracQLearning, QLearning, TableLearner, make_learner
from services.learner.params import DEFAULT_PARAMS, LearnerParams
from services.learner.step import settle_step


@pytest.fixture(params=[FracQLearning, QLearning], ids=["frac", "q"])
def kind(request):
    return request.param


def test_table_shapes_and_initial_state(kind):
    learner = kind(seed=0)
    assert learner.q.shape == ((4, 5) if kind is FracQLearning else (4, 45))
    assert not learner.q.any()
    assert learner.state == 1 and learner.step == 0 and learner.penalty_count == 0


def test_choice_is_consistent_with_the_catalogue(kind):
    learner = kind(seed=3)
    for _ in range(200):
        choice = learner.choose(learner.state)
        assert 0 <= choice.category <= 4
        assert learner.catalogue.action(choice.action).category == learner.catalogue.categories[choice.category]


def test_q_update_hand_computed():
    learner = FracQLearning(seed=0)  # alpha 0.9, gamma 0.5
    learner.q = np.array([[0, 0, 0, 0, 0], [0, 2.0, 0, 0, 0], [4.0, 0, 8.0, 0, 0], [0, 0, 0, 0, 0]])
    # Q[1,1] += 0.9 * (5 + 0.5 * max(Q[2]) - Q[1,1]) = 2 + 0.9 * (5 + 4 - 2) = 8.3
    learner.learn(1, Choice(category=1, action="greet_hello", column=1, rank=1), 5.0, 2)
    assert learner.q[1, 1] == pytest.approx(8.3)
    # Q[2,0] += 0.9 * (-10 + 0.5 * max(Q[0]) - 4) = 4 + 0.9 * (-14) = -8.6
    learner.learn(2, Choice(category=0, action="dance_wave_left", column=0, rank=2), -10.0, 0)
    assert learner.q[2, 0] == pytest.approx(-8.6)
    # same state: the max is taken before the update. Q[2,2] = 8 + 0.9 * (10 + 0.5 * 8 - 8) = 13.4
    learner.learn(2, Choice(category=2, action="ask_hobby", column=2, rank=1), 10.0, 2)
    assert learner.q[2, 2] == pytest.approx(13.4)
    assert learner.state == 2 and learner.step == 3


def test_traditional_update_is_per_action():
    learner = QLearning(seed=0)
    column = learner.catalogue.index_of["joke_owl"]
    learner.learn(1, Choice(category=4, action="joke_owl", column=column, rank=1), 10.0, 3)
    expected = np.zeros((4, 45))
    expected[1, column] = 9.0  # 0.9 * (10 + 0.5 * 0 - 0)
    np.testing.assert_allclose(learner.q, expected)


def test_r_values_and_tau_timers():
    learner = FracQLearning(seed=0)  # C_m 15, t_s 3
    assert [learner.r_value(c) for c in range(5)] == [0.0] * 5  # never chosen: no penalty
    history = [2, 4, 2, 0]
    expected = [
        [0, 0, 15, 0, 0],
        [0, 0, 10, 0, 15],
        [0, 0, 15, 0, 10],
        [15, 0, 10, 0, 5],
    ]
    for category, r_values in zip(history, expected):
        action = learner.catalogue.actions[learner.catalogue.actions_in[category][0]].id
        learner.learn(1, Choice(category=category, action=action, column=category, rank=1), 5.0, 1)
        assert [learner.r_value(c) for c in range(5)] == pytest.approx(r_values)
    # the ranked values are Q - R
    np.testing.assert_allclose(learner.values(1), learner.q[1] - np.array(expected[-1]))


def _rank_frequencies(learner, state, draws):
    counts = np.zeros(len(learner.values(state)))
    for _ in range(draws):
        counts[learner.choose(state).column] += 1
    return counts


def _expected(order, n, params=DEFAULT_PARAMS):
    p = np.full(n, params.uniform_probability / n)
    for rank, column in enumerate(order):
        p[column] += params.top_probabilities[rank]
    return p


def test_selection_frequencies_follow_060_025_013_002():
    learner = FracQLearning(seed=11)
    learner.q = np.array([[0] * 5, [1.0, 5.0, 3.0, 4.0, 2.0], [0] * 5, [0] * 5])
    draws = 40_000
    counts = _rank_frequencies(learner, 1, draws)
    expected = _expected([1, 3, 2], 5)  # ranks: col 1 (5), col 3 (4), col 2 (3)
    assert stats.chisquare(counts, expected * draws).pvalue > 0.001
    np.testing.assert_allclose(counts / draws, expected, atol=0.01)


def test_r_values_reorder_the_ranks():
    learner = FracQLearning(seed=12)
    learner.q = np.array([[0] * 5, [1.0, 5.0, 3.0, 4.0, 2.0], [0] * 5, [0] * 5])
    learner.tau = [3, 0, 3, 1, 3]  # col 1 chosen last step (R 15), col 3 the step before (R 10)
    # values: [1, -10, 3, -6, 2] -> ranks col 2, col 4, col 0
    np.testing.assert_allclose(learner.values(1), [1, -10, 3, -6, 2])
    draws = 40_000
    counts = _rank_frequencies(learner, 1, draws)
    expected = _expected([2, 4, 0], 5)
    assert stats.chisquare(counts, expected * draws).pvalue > 0.001


def test_ties_are_broken_at_random():
    learner = QLearning(seed=5)  # all 45 actions tie at 0: every action equally likely
    draws = 45_000
    counts = _rank_frequencies(learner, 1, draws)
    assert stats.chisquare(counts).pvalue > 0.001


def test_frac_picks_actions_uniformly_inside_the_category():
    learner = FracQLearning(seed=8)
    learner.q = np.array([[0] * 5, [0, 0, 0, 0, 50.0], [0] * 5, [0] * 5])
    jokes = learner.catalogue.actions_in[4]
    counts = {learner.catalogue.actions[i].id: 0 for i in jokes}
    for _ in range(32_000):
        learner.tau = [3] * 5  # keep R at 0 so category 4 stays rank 1
        choice = learner.choose(1)
        if choice.category == 4:
            counts[choice.action] += 1
    assert stats.chisquare(list(counts.values())).pvalue > 0.001


def _penalty_step(learner, reward=-5.0, next_state=1):
    choice = learner.choose(learner.state)
    return learner.learn(learner.state, choice, reward, next_state)


def test_forgetting_on_exactly_the_t_f_th_consecutive_penalty():
    learner = FracQLearning(seed=1, params=LearnerParams(t_f=4))
    learner.q = np.ones((4, 5))
    for count in range(1, 4):
        outcome = _penalty_step(learner)
        assert not outcome.forgot and outcome.penalty_count == count
        assert learner.q.any()
    outcome = _penalty_step(learner)
    assert outcome.forgot and outcome.penalty_count == 0
    assert not learner.q.any()


def test_a_positive_reward_restarts_the_count():
    learner = FracQLearning(seed=1)  # t_f 10
    learner.q = np.ones((4, 5))
    for _ in range(9):
        _penalty_step(learner)
    assert learner.penalty_count == 9
    assert _penalty_step(learner, reward=5.0, next_state=2).penalty_count == 0
    for _ in range(9):
        assert not _penalty_step(learner).forgot
    assert _penalty_step(learner).forgot


def test_traditional_q_learning_never_forgets():
    learner = QLearning(seed=1)
    for _ in range(50):
        outcome = _penalty_step(learner, reward=-10.0, next_state=0)
        assert not outcome.forgot
    assert learner.q.any()


def test_same_seed_same_choices(kind):
    a, b = kind(seed=42), kind(seed=42)
    assert [a.choose(1).action for _ in range(100)] == [b.choose(1).action for _ in range(100)]


@pytest.mark.parametrize(
    ("params", "message"),
    [
        (dict(top_probabilities=(0.6, 0.3, 0.13)), "add up to 1"),
        (dict(uniform_probability=0.5), "add up to 1"),
        (dict(alpha=1.5), "alpha"),
        (dict(gamma=-0.1), "gamma"),
        (dict(t_f=0), "t_f"),
        (dict(c_m=0.0), "c_m"),
        (dict(t_s=-3.0), "t_s"),
    ],
)
def test_parameters_are_checked(params, message):
    with pytest.raises(ValueError, match=message):
        LearnerParams(**params)


@pytest.mark.parametrize("state", [-1, 4, 1.5, "1"])
def test_bad_states_are_refused(kind, state):
    learner = kind(seed=0)
    with pytest.raises(ValueError, match="state"):
        learner.choose(state)


def test_all_table_1_parameters_are_configurable():
    params = LearnerParams(alpha=0.5, gamma=0.9, t_f=3, c_m=6.0, t_s=2.0)
    learner = FracQLearning(seed=0, params=params)
    learner.learn(1, Choice(category=0, action="dance_wave_left", column=0, rank=1), 10.0, 1)
    assert learner.q[1, 0] == pytest.approx(5.0)  # 0.5 * (10 + 0.9 * 0)
    assert learner.r_value(0) == pytest.approx(6.0)
    learner.learn(1, Choice(category=1, action="greet_hello", column=1, rank=1), 10.0, 1)
    assert learner.r_value(0) == pytest.approx(3.0)  # 6 * (2 - 1) / 2


# --- the baselines, step by step ---------------------------------------------------------
def _category_choice(learner, category):
    action = learner.catalogue.actions[learner.catalogue.actions_in[category][0]].id
    return Choice(category=category, action=action, column=category, rank=1)


def test_discounted_ucb_counts_sums_and_index_by_hand():
    learner = make_learner("ducb", params=LearnerParams(discount=0.5, xi=0.5), seed=0)
    assert learner.values(1) == [math.inf] * 5  # nothing counted: every category first
    learner.learn(1, _category_choice(learner, 0), 10.0, 3)  # scaled (10 + 10) / 20 = 1.0
    learner.learn(3, _category_choice(learner, 1), -10.0, 0)  # scaled 0.0
    # counts decay by 0.5 before the chosen one gains 1: c0 = 1 * 0.5, c1 = 1; sums c0 = 0.5, c1 = 0
    assert learner.counts == [0.5, 1.0, 0.0, 0.0, 0.0]
    assert learner.sums == [0.5, 0.0, 0.0, 0.0, 0.0]
    # index = S/N + 2 sqrt(xi ln(sum N) / N), sum N = 1.5, ln 1.5 = 0.405465
    values = learner.values(0)
    assert values[0] == pytest.approx(1.0 + 2 * 0.636761, abs=1e-6)  # sqrt(0.5 * 0.405465 / 0.5)
    assert values[1] == pytest.approx(0.0 + 2 * 0.450258, abs=1e-6)  # sqrt(0.5 * 0.405465 / 1)
    assert values[2:] == [math.inf] * 3
    assert {learner.choose().category for _ in range(200)} == {2, 3, 4}  # the never-counted, ties at random
    learner.learn(0, _category_choice(learner, 0), 5.0, 2)  # scaled 0.75
    assert learner.counts == [1.25, 0.5, 0.0, 0.0, 0.0] and learner.sums == [1.0, 0.0, 0.0, 0.0, 0.0]


def test_epsilon_greedy_estimate_by_hand_and_its_exploration():
    learner = make_learner("egreedy", params=LearnerParams(epsilon=0.0, step_size=0.3), seed=0)
    learner.learn(1, _category_choice(learner, 2), 5.0, 2)  # scaled 0.75: 0.5 + 0.3 * 0.25
    assert learner.estimate[2] == pytest.approx(0.575)
    learner.learn(2, _category_choice(learner, 2), -10.0, 0)  # 0.575 + 0.3 * (0 - 0.575)
    assert learner.estimate == pytest.approx([0.5, 0.5, 0.4025, 0.5, 0.5])
    assert 2 not in {learner.choose().category for _ in range(500)}  # greedy: the others tie at 0.5
    exploring = make_learner("egreedy", params=LearnerParams(epsilon=0.2), seed=1)
    exploring.learn(1, _category_choice(exploring, 4), 10.0, 3)  # category 4 leads with 0.65
    draws = 20_000
    counts = np.bincount([exploring.choose().category for _ in range(draws)], minlength=5)
    assert stats.chisquare(counts, np.array([0.04, 0.04, 0.04, 0.04, 0.84]) * draws).pvalue > 0.001


def test_recovering_bandit_keeps_a_mean_per_delay_by_hand():
    learner = make_learner("recovering", params=LearnerParams(max_delay=3), seed=0)
    learner.learn(1, _category_choice(learner, 1), 10.0, 1)  # category 1 at delay 3 (never chosen): 1.0
    learner.learn(1, _category_choice(learner, 1), -10.0, 1)  # again at once, delay 1: 0.0
    learner.learn(1, _category_choice(learner, 0), -5.0, 1)  # category 0 at delay 3: 0.25
    assert learner.counts[1] == [1.0, 0.0, 1.0] and learner.sums[1] == [0.0, 0.0, 1.0]
    assert learner.counts[0] == [0.0, 0.0, 1.0] and learner.sums[0] == [0.0, 0.0, 0.25]
    assert learner.delay == [1, 2, 3, 3, 3]
    assert learner.values(1) == [math.inf] * 5  # category 0 at delay 1 and 1 at delay 2 never seen
    learner.delay = [3, 1, 3, 3, 3]
    bonus = math.sqrt(2 * math.log(3 + 2) / 1.0)  # t = 3 steps so far
    assert learner.values(1)[:2] == pytest.approx([0.25 + bonus, 0.0 + bonus])


def test_random_choice_learns_nothing_and_is_uniform():
    learner = make_learner("random", seed=2)
    before = learner.to_state().tables
    draws = 45_000
    counts = np.bincount([learner.catalogue.index_of[learner.choose().action] for _ in range(draws)], minlength=45)
    assert stats.chisquare(counts).pvalue > 0.001
    learner.learn(
        1, Choice(category=4, action="joke_owl", column=learner.catalogue.index_of["joke_owl"], rank=0), -10.0, 0
    )
    assert learner.to_state().tables == before == {} and learner.state == 0 and learner.penalty_count == 1


@pytest.mark.parametrize("algorithm", list(ALGORITHMS))
def test_every_algorithm_chooses_within_the_catalogue_and_never_forgets_unless_frac(algorithm):
    learner = make_learner(algorithm, seed=3)
    for _ in range(60):
        choice = learner.choose()
        assert learner.catalogue.action(choice.action).category == learner.catalogue.categories[choice.category]
        outcome = learner.learn(learner.state, choice, -5.0, 1)
        assert outcome.forgot == (algorithm == "frac" and outcome.step % 10 == 0)


def test_q_is_read_only_and_says_how_to_set_it(kind):
    learner = kind(seed=0)
    with pytest.raises(ValueError, match=r"read-only .* `learner\.q = table`"):
        learner.q[1] = 5.0
    with pytest.raises(ValueError, match="read-only"):
        learner.q[1][0] = 5.0
    assert not learner.q.any()
    table = np.zeros(learner.q.shape)
    table[1, 0] = 5.0
    learner.q = table  # the setter
    assert learner.q[1, 0] == 5.0
    assert (learner.q + 1)[1, 0] == 6.0  # arithmetic on it gives ordinary arrays


def test_unknown_algorithm_names_the_choices():
    with pytest.raises(
        ValueError, match="'sarsa' is unknown; expected one of frac, q, random, egreedy, ducb, recovering"
    ):
        make_learner("sarsa")


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_what_the_console_is_shown_of_each_algorithm_goes_over_the_bus(algorithm: str) -> None:
    """``Learner.shown``: its columns, what it ranks now (an infinite index as None), FRAC's and Q's tables."""
    catalogue = load_catalogue()
    learner = make_learner(algorithm, catalogue=catalogue, seed=3)
    fresh = learner.shown("r1")
    for talk in (9.0, 0.0):
        settle_step(learner, learner.choose(), talk, 30.0, None)
    shown = decode_checked(encode(learner.shown("r1")), LearnerTables)  # what a console hears
    over_actions = algorithm in ("q", "random")
    assert shown.columns == (tuple(a.id for a in catalogue.actions) if over_actions else catalogue.categories)
    assert (shown.algorithm, shown.step, shown.state) == (algorithm, 2, learner.state)
    assert len(shown.values) == len(shown.columns)
    if isinstance(learner, TableLearner):
        assert shown.q == tuple(map(tuple, learner.q.tolist()))
        assert shown.r == tuple(learner.r_value(c) for c in range(catalogue.n_categories))
        # nothing learned yet: Q is 0 and every timer at its cap (R 0), so it ranks zeros
        assert fresh.values == (0.0,) * len(fresh.columns) and set(fresh.r) == {0.0}
    else:
        assert shown.q == () and shown.r == ()
    if algorithm in ("ducb", "recovering"):
        assert fresh.values == (None,) * catalogue.n_categories  # never tried: an infinite index
