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
from contextlib import AbstractContextManager

from services.common.fleet_node import FleetNode
from services.learner.host import HostNode, LearnerConfig, LearnerHost


def robot_node(name: str, config: LearnerConfig) -> FleetNode:
    """The node of one robot's learner: its robot's concrete keys only (the router's ACL of a robot)."""
    return FleetNode(name, config, only=config.robot)


def main(
    config: LearnerConfig,
    stop: threading.Event,
    node_factory: Callable[[str, LearnerConfig], AbstractContextManager[HostNode]] = robot_node,
) -> int:
    """``node_factory``: the node the learner runs on (a ``FakeFleetNode`` in tests, services/common/fake_node.py)."""
    with node_factory("learner", config) as node:
        LearnerHost(config, node, one_robot=True, stop=stop).serve([config.robot], stop)
    return 0
