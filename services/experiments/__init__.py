"""Experiments: the paper's protocol and analysis as commands, and virtual experiments at scale.

- ``study``, ``runners``, ``questionnaire``: ``manami experiment`` (parts A and B, counterbalanced).
- ``analysis``, ``stats``: ``manami analyze`` (Welch's t-test with SciPy, effect sizes).
- ``figures``: ``manami figures`` (the paper's Fig. 7 and 8) and the virtual experiment's plots.
- ``population``, ``policies``, ``virtual``, ``report``: ``manami virtual``, N simulated participants
  advancing together in NumPy arrays under the per-step learner's rules, and the baselines.
"""
