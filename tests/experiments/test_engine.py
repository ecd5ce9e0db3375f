"""The vectorized engine follows the per-step rules: the person draw by draw, the learners element-wise,
the selection in distribution."""

import random

import numpy as np
import pytest
from scipy import stats

from protocol.catalogue import load_catalogue
from services.experiments.policies import POLICIES, FracLearners, QLearners, TableLearners, make_policy, pick_ranked
from services.experiments.population import EMOTION_ORDER, Population, Scorer
from services.experiments.virtual import VirtualConfig, draw_population, run_algorithm
from services.learner.algorithms import ALGORITHMS, Choice, FracQLearning, QLearning, make_learner
from services.learner.params import LearnerParams
from services.learner.scoring import reward_for, state_from_score, total_score
from services.participant.person import PersonParams, SimulatedPerson

CATALOGUE = load_catalogue()
PARAMS = [
    LearnerParams(),
    LearnerParams(alpha=0.5, gamma=0.9, t_f=3, c_m=7.0, t_s=2.5),
]


def test_population_gives_exactly_what_simulated_persons_give():
    """Fed the draws a SimulatedPerson makes, the arrays give the same readings and boredom, every step."""
    n, steps = 12, 250
    draw = np.random.default_rng(5)
    preferences = draw.uniform(0.15, 1.0, (n, CATALOGUE.n_categories))
    rates = {
        "category_boredom": draw.uniform(0.1, 0.4, n),
        "action_boredom": draw.uniform(0.3, 0.6, n),
        "recovery": draw.uniform(0.6, 0.95, n),
    }
    persons = [
        SimulatedPerson(
            CATALOGUE,
            seed=i,
            params=PersonParams(preferences=tuple(preferences[i]), **{k: float(v[i]) for k, v in rates.items()}),
        )
        for i in range(n)
    ]
    twins = [random.Random(i) for i in range(n)]  # the same stream each person draws from
    population = Population(CATALOGUE, preferences, PersonParams(), **rates)
    scorer = Scorer(PersonParams(), LearnerParams().rewards)
    for _ in range(steps):
        actions = draw.integers(0, CATALOGUE.n_actions, n)
        draws = np.array([[t.gauss(0.0, 1.0), t.gauss(0.0, 1.0), t.gauss(0.0, 1.0), t.random()] for t in twins])
        readings = population.respond_with(actions, *draws.T)
        responses = [p.respond(CATALOGUE.actions[a].id) for p, a in zip(persons, actions)]
        assert readings.talk_seconds.tolist() == [r.talk_seconds for r in responses]
        assert readings.distance_cm.tolist() == [r.distance_cm for r in responses]
        assert [EMOTION_ORDER[k] for k in readings.emotion] == [r.emotion for r in responses]
        assert readings.engagement.tolist() == [r.engagement for r in responses]
        score = scorer.score(readings)
        assert score.tolist() == [total_score(r.talk_seconds, r.distance_cm, r.emotion) for r in responses]
        next_state = scorer.next_state(score)
        assert next_state.tolist() == [state_from_score(s) for s in score.tolist()]
        assert scorer.reward(next_state).tolist() == [reward_for(s) for s in next_state.tolist()]
    for i, person in enumerate(persons):
        assert population.category_boredom[i].tolist() == person.category_boredom
        assert population.action_boredom[i].tolist() == person.action_boredom


def test_population_freshness_is_the_boredom_before_the_presentation():
    population = Population(CATALOGUE, np.full((1, 5), 0.8), PersonParams(noise=0.0))
    action = np.array([CATALOGUE.actions_in[2][0]])
    zeros = np.zeros(1)
    first = population.respond_with(action, zeros, zeros, zeros, zeros)
    second = population.respond_with(action, zeros, zeros, zeros, zeros)
    assert first.freshness[0] == 1.0
    assert second.freshness[0] == pytest.approx((1 - 0.25) * (1 - 0.45))
    assert second.engagement[0] == pytest.approx(0.8 * 0.75 * 0.55)


def _per_step(algorithm, n, params):
    kind = FracQLearning if algorithm == "frac" else QLearning
    return [kind(catalogue=CATALOGUE, params=params, seed=i) for i in range(n)]


@pytest.mark.parametrize("params", PARAMS, ids=["table1", "other"])
@pytest.mark.parametrize("algorithm", ["frac", "q"])
def test_learners_update_element_wise_as_the_per_step_learner(algorithm, params):
    """The engine's choices, fed to N per-step learners: Q, tau, penalties, forgetting and S agree exactly."""
    n, steps = 40, 300
    kind = FracLearners if algorithm == "frac" else QLearners
    engine = kind(n, CATALOGUE, np.random.default_rng(1), params)
    learners = _per_step(algorithm, n, params)
    draw = np.random.default_rng(2)
    forgets = 0
    for _ in range(steps):
        for learner, row in zip(learners, engine.r_values()):
            assert [learner.r_value(c) for c in range(CATALOGUE.n_categories)] == row.tolist()
        category, action = engine.choose()
        # mostly penalties, so streaks reach t_f and the learners forget
        next_state = draw.choice(4, size=n, p=[0.55, 0.3, 0.1, 0.05])
        reward = np.array(params.rewards)[next_state]
        engine.learn(category, action, reward, next_state)
        column = category if algorithm == "frac" else action
        for i, learner in enumerate(learners):
            choice = Choice(
                category=int(category[i]),
                action=CATALOGUE.actions[action[i]].id,
                column=int(column[i]),
                rank=int(engine.last_rank[i]),
            )
            outcome = learner.learn(learner.state, choice, float(reward[i]), int(next_state[i]))
            assert outcome.forgot == engine.forgot[i]
            forgets += outcome.forgot
        assert np.array_equal(engine.q, np.stack([lr.q for lr in learners]))
        assert np.array_equal(engine.row_max, engine.q.max(axis=2))
        assert engine.tau.tolist() == [lr.tau for lr in learners]
        assert engine.penalty_count.tolist() == [lr.penalty_count for lr in learners]
        assert engine.state.tolist() == [lr.state for lr in learners]
    assert forgets > (20 if algorithm == "frac" else -1)
    if algorithm == "q":
        assert forgets == 0


@pytest.mark.parametrize("kind", [FracLearners, QLearners])
def test_forgetting_on_the_t_f_th_penalty(kind):
    engine = kind(1, CATALOGUE, np.random.default_rng(0), LearnerParams(t_f=4))
    forgot_at = []
    for step in range(1, 10):
        category, action = engine.choose()
        engine.learn(category, action, np.array([-5.0]), np.array([1]))
        assert engine.q.any() or engine.forgot[0]
        if engine.forgot[0]:
            forgot_at.append(step)
    assert forgot_at == ([4, 8] if kind is FracLearners else [])
    assert engine.penalty_count[0] == (1 if kind is FracLearners else 9)


def _frequencies_per_step(learner, state, draws):
    counts = np.zeros(len(learner.values(state)), dtype=np.int64)
    for _ in range(draws):
        counts[learner.choose(state).column] += 1
    return counts


@pytest.mark.parametrize(
    ("algorithm", "row", "tau", "expected"),
    [
        # ties at the top: ranks 1 and 2 both land on {0, 1}; rank 3 on column 2; 0.02 spread over 5
        ("frac", [3.0, 3.0, 1.0, 0.0, -2.0], [3, 3, 3, 3, 3], [0.429, 0.429, 0.134, 0.004, 0.004]),
        # R-values 15, 10, 5, 0, 0 reorder the values to [-5, 2, 3, 4, -1]: ranks on columns 3, 2, 1
        ("frac", [10.0, 12.0, 8.0, 4.0, -1.0], [0, 1, 2, 3, 3], [0.004, 0.134, 0.254, 0.604, 0.004]),
    ],
)
def test_selection_probabilities_match_the_per_step_learner(algorithm, row, tau, expected):
    n = 40_000
    learner = FracQLearning(catalogue=CATALOGUE, seed=3)
    q = np.zeros((4, 5))
    q[2] = row
    learner.q = q
    learner.tau = list(tau)
    per_step = _frequencies_per_step(learner, 2, n)
    engine = FracLearners(n, CATALOGUE, np.random.default_rng(4))
    engine.set_q(q)
    engine.tau[:] = tau
    engine.state[:] = 2
    category, action = engine.choose()
    vectorized = np.bincount(category, minlength=5)
    expected = np.array(expected)
    for counts in (per_step, vectorized):
        assert stats.chisquare(counts, expected * n).pvalue > 1e-4
    assert stats.chi2_contingency(np.stack([per_step, vectorized])).pvalue > 1e-4
    # the randomizing process: the action is uniform inside its category
    jokes = action[category == np.argmax(expected)]
    members = CATALOGUE.actions_in[int(np.argmax(expected))]
    assert stats.chisquare(np.array([np.sum(jokes == m) for m in members])).pvalue > 1e-4


def test_q_learning_selection_over_45_actions_matches():
    n = 40_000
    values = np.random.default_rng(8).integers(-3, 4, 45).astype(float)  # many ties
    learner = QLearning(catalogue=CATALOGUE, seed=9)
    q = np.zeros((4, 45))
    q[1] = values
    learner.q = q
    per_step = _frequencies_per_step(learner, 1, n)
    engine = QLearners(n, CATALOGUE, np.random.default_rng(10))
    engine.set_q(q)
    _, action = engine.choose()
    vectorized = np.bincount(action, minlength=45)
    # expected by hand from the rule: rank k's value, uniform among the columns holding it
    ranked = sorted(values, reverse=True)
    expected = np.full(45, 0.02 / 45)
    for p, target in zip((0.60, 0.25, 0.13), ranked[:3]):
        tied = values == target
        expected[tied] += p / tied.sum()
    for counts in (per_step, vectorized):
        assert stats.chisquare(counts, expected * n).pvalue > 1e-4
    assert np.array_equal(np.bincount(engine.last_rank, minlength=4) > 0, [True] * 4)


def test_pick_ranked_ranks_follow_the_probabilities():
    n = 100_000
    values = np.tile(np.array([5.0, 4.0, 3.0, 2.0, 1.0]), (n, 1))
    u = np.random.default_rng(11).random((2, n))
    column, rank = pick_ranked(values, np.array([0.60, 0.85, 0.98]), u[0], u[1])
    uniform = rank == 0
    assert np.array_equal(column[~uniform], rank[~uniform] - 1)
    observed = np.bincount(rank, minlength=4)[[1, 2, 3, 0]]
    assert stats.chisquare(observed, np.array([0.60, 0.25, 0.13, 0.02]) * n).pvalue > 1e-4


@pytest.mark.parametrize("algorithm", ["frac", "q"])
def test_a_whole_virtual_run_replays_through_the_per_step_learner(algorithm):
    """Trace of the engine with its population, replayed choice by choice: the same final Q-tables."""
    config = VirtualConfig(participants=30, steps=200, algorithms=(algorithm,), seed=4)
    preferences, rates = draw_population(config, CATALOGUE)
    policy = (FracLearners if algorithm == "frac" else QLearners)(30, CATALOGUE, np.random.default_rng(0))
    run = run_algorithm(algorithm, config, CATALOGUE, preferences, rates, keep_trace=True, policy=policy)
    learners = _per_step(algorithm, 30, LearnerParams())
    trace = run.trace
    for t in range(config.steps):
        readings = trace.readings[t]
        for i, learner in enumerate(learners):
            assert learner.state == trace.state[t][i]
            score = total_score(
                float(readings.talk_seconds[i]), float(readings.distance_cm[i]), EMOTION_ORDER[readings.emotion[i]]
            )
            next_state = state_from_score(score)
            assert next_state == trace.next_state[t][i]
            action = int(trace.action[t][i])
            choice = Choice(
                category=int(trace.category[t][i]),
                action=CATALOGUE.actions[action].id,
                column=int(trace.category[t][i]) if algorithm == "frac" else action,
                rank=1,
            )
            learner.learn(learner.state, choice, reward_for(next_state), next_state)
    assert np.array_equal(policy.q, np.stack([lr.q for lr in learners]))
    assert run.forgets.tolist() == np.sum(trace.forgot, axis=0).tolist()
    assert isinstance(policy, TableLearners)


BASELINE_TABLES = {
    "random": (),
    "egreedy": ("estimate",),
    "ducb": ("counts", "sums"),
    "recovering": ("delay", "counts", "sums"),
}


@pytest.mark.parametrize(
    "params",
    [
        LearnerParams(),
        LearnerParams(epsilon=0.3, step_size=0.5, discount=0.7, xi=1.2, max_delay=3, rewards=(-4.0, -1.0, 2.0, 8.0)),
    ],
    ids=["defaults", "other"],
)
@pytest.mark.parametrize("name", list(BASELINE_TABLES))
def test_baselines_update_element_wise_as_the_per_step_learner(name, params):
    """The engine's choices, fed to N per-step learners: every table agrees exactly after every step, the
    values each ranks agree (to the last bits of a log), and a greedy choice is a per-step best."""
    n, steps = 30, 250
    engine = make_policy(name, n, CATALOGUE, np.random.default_rng(1), params)
    learners = [make_learner(name, catalogue=CATALOGUE, params=params, seed=i) for i in range(n)]
    draw = np.random.default_rng(2)
    for _ in range(steps):
        values = np.array([lr.values(lr.state) for lr in learners])
        if name != "random":
            index = engine.estimate if name == "egreedy" else engine.index()
            np.testing.assert_allclose(values, index, rtol=1e-13)  # inf where the engine has inf
        category, action = engine.choose()
        if name in ("ducb", "recovering"):  # no exploration: the engine took a per-step best
            assert (values[np.arange(n), category] >= values.max(axis=1) * (1 - 1e-12)).all()
        next_state = draw.choice(4, size=n, p=[0.3, 0.3, 0.2, 0.2])
        reward = np.array(params.rewards)[next_state]
        engine.learn(category, action, reward, next_state)
        for i, learner in enumerate(learners):
            column = int(action[i]) if name == "random" else int(category[i])
            choice = Choice(category=int(category[i]), action=CATALOGUE.actions[action[i]].id, column=column, rank=1)
            learner.learn(learner.state, choice, float(reward[i]), int(next_state[i]))
        for table in BASELINE_TABLES[name]:
            assert getattr(engine, table).tolist() == [getattr(lr, table) for lr in learners], table
    assert engine.rng is not None and all(lr.step == steps for lr in learners)


def test_every_registered_algorithm_has_a_vectorized_twin_checked_here():
    assert set(POLICIES) == set(ALGORITHMS) == {"frac", "q", *BASELINE_TABLES}


@pytest.mark.parametrize("name", list(BASELINE_TABLES))
def test_baseline_selection_matches_the_per_step_learner(name):
    """Trained alike, the engine's N choosers and one per-step learner asked N times choose alike in
    distribution: the category and the action inside it."""
    n, params = 20_000, LearnerParams(epsilon=0.2)
    engine = make_policy(name, n, CATALOGUE, np.random.default_rng(5), params)
    learner = make_learner(name, catalogue=CATALOGUE, params=params, seed=6)
    history = [(3, 5.0), (1, -10.0), (3, 10.0), (0, -5.0), (2, 5.0), (4, -10.0), (3, 5.0), (3, -5.0)]
    for category, reward in history:  # the same steps for all
        action = CATALOGUE.actions_in[category][0]
        state = np.full(n, 2)
        engine.learn(np.full(n, category), np.full(n, action), np.full(n, reward), state)
        learner.learn(
            learner.state,
            Choice(
                category=category,
                action=CATALOGUE.actions[action].id,
                column=action if name == "random" else category,
                rank=1,
            ),
            reward,
            2,
        )
    ours = [learner.choose() for _ in range(n)]
    engine_category, engine_action = engine.choose()
    if name in ("egreedy", "random"):
        per_step = np.bincount([c.category for c in ours], minlength=5)
        vectorized = np.bincount(engine_category, minlength=5)
        assert stats.chi2_contingency(np.stack([per_step, vectorized]) + 1).pvalue > 1e-4
    else:  # deterministic but for ties: the same best categories, each about equally often
        assert set(np.unique(engine_category)) == {c.category for c in ours}
    actions = np.bincount([CATALOGUE.index_of[c.action] for c in ours], minlength=45)
    assert stats.chi2_contingency(np.stack([actions, np.bincount(engine_action, minlength=45)]) + 1).pvalue > 1e-4
