"""The learner service of one robot: a learner host (host.py) with one session, ``config.robot``'s.

After every step the learner state, with the step's record, is saved and the record appended to the
step log (``SessionStore``: durable by default, and whole through a crash at any moment), then the
record is published on ``learner/step`` and one line is printed. A restart on the same data folder
resumes the learner exactly and mends the log. It uses its robot's keys only, and ends when its
``learner.steps`` (or ``duration``) are done or an operator stops it.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

from services.common.fleet_node import robot_node
from services.common.service import Node
from services.learner.host import LearnerConfig, LearnerHost


def main(
    config: LearnerConfig,
    stop: threading.Event,
    node_factory: Callable[[str, LearnerConfig], Node] = robot_node,
) -> int:
    """``node_factory``: the node the learner runs on (a ``FakeNode`` in tests, services/common/fake_node.py)."""
    with node_factory("learner", config) as node:
        LearnerHost(config, node, one_robot=True, stop=stop).serve([config.robot], stop)
    return 0
