"""The learner: FRAC-Q-learning and traditional Q-learning exactly as the paper defines them, and
the virtual study's baselines, all behind one interface (``Learner``) and one registry (``ALGORITHMS``).

Each name is imported from its module: the learners from ``algorithms``, the parameters from
``params``, the state scores and rewards from ``scoring``, saving and loading from ``persistence``.

>>> from services.learner.algorithms import FracQLearning
>>> from services.learner.scoring import estimate_state, reward_for
>>> learner = FracQLearning(seed=1)
>>> choice = learner.choose(learner.state)
>>> next_state = estimate_state(talk_seconds=9, distance_cm=35, emotion="happy")
>>> outcome = learner.learn(learner.state, choice, reward_for(next_state), next_state)
"""
