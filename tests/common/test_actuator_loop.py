"""The actuator's policy as a pure core (``ActuatorLoop``), and the actuators' one loop on an
in-memory node (``FakeNode``), serving one robot or two: the real motion core on its simulated arms,
no router."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import msgspec
import pytest

from protocol import keys
from protocol.catalogue import Motion, load_catalogue
from protocol.messages import ActionCommand, ActuatorDone, ArmsPose
from services.common.actuator_service import ActuatorLoop, SafetyEvent, run_actuator_service
from services.common.backends import BackendError
from services.config import load_config
from services.common.fake_node import FakeNode, running
from services.motion.backends import BACKENDS
from services.motion.backends.simulated import SimulatedArms, SimulatedArmsOptions
from services.motion.core import MotionCore

ACTIONS = {action.motion: action for action in load_catalogue().actions}
WAVE, DANCE = ACTIONS[Motion.WAVE_RIGHT], ACTIONS[Motion.FLAP]


def command(step: int, action=WAVE) -> ActionCommand:
    return ActionCommand(robot="r1", step=step, category=0, action=action)


def make_loop(idle_rest: float = 0.0) -> tuple[ActuatorLoop, SimulatedArms]:
    arms = SimulatedArms(SimulatedArmsOptions())
    return ActuatorLoop(MotionCore("r1", arms), idle_rest, now=0.0), arms


def test_the_newest_command_of_a_batch_is_performed_the_older_ones_are_stale() -> None:
    loop, arms = make_loop()
    done, pose = loop.take([command(1), command(2, DANCE), command(3)], now=1.0)
    assert done == ActuatorDone(robot="r1", step=3, service="motion")
    assert isinstance(pose, ArmsPose) and pose.reason == "done" and pose.at_rest and pose.step == 3
    assert list(arms.performed) == [Motion.WAVE_RIGHT] and loop.core.stale == 2


def test_a_command_not_in_the_catalogue_is_refused_and_makes_the_one_queued_before_it_no_stale() -> None:
    loop, arms = make_loop()
    stranger = msgspec.structs.replace(DANCE, id="ask_name", words="Tell me your full name")
    out = loop.take([command(1), command(2, DANCE), command(2, stranger)], now=1.0)
    refused, done, pose = out
    assert (refused.step, refused.ok) == (
        2,
        False,
    ) and "action 'ask_name' is not in the robot's catalogue" in refused.error
    assert done == ActuatorDone(robot="r1", step=2, service="motion") and isinstance(pose, ArmsPose)
    assert list(arms.performed) == [Motion.FLAP] and (loop.core.stale, loop.core.failed, loop.core.refused) == (1, 1, 1)
    (only,) = loop.take([command(3, stranger)], now=2.0, stopping=True)  # refused while stopping too
    assert not only.ok and list(arms.performed) == [Motion.FLAP]


def test_a_command_before_a_safety_event_is_not_performed() -> None:
    loop, arms = make_loop()
    out = loop.take([command(4), SafetyEvent("learner lost"), command(5, DANCE)], now=2.0)
    assert [type(m) for m in out] == [ArmsPose, ActuatorDone, ArmsPose]
    assert out[0].reason == "learner lost" and out[1].step == 5
    assert list(arms.performed) == [Motion.FLAP] and loop.core.stale == 1
    (only_safe,) = loop.take([command(6), SafetyEvent("learner lost")], now=3.0)
    assert only_safe.reason == "learner lost" and list(arms.performed) == [Motion.FLAP] and loop.core.stale == 2


def test_nothing_is_performed_while_stopping() -> None:
    loop, arms = make_loop()
    assert loop.take([command(1)], now=1.0, stopping=True) == [] and list(arms.performed) == []


def test_the_idle_rest_is_due_once_per_quiet_spell() -> None:
    loop, _ = make_loop(idle_rest=30.0)
    assert not loop.idle_due(29.9)
    assert loop.idle_due(30.0) and not loop.idle_due(100.0)
    loop.take([command(1)], now=100.0)
    assert not loop.idle_due(129.0) and loop.idle_due(130.0)
    never, _ = make_loop(idle_rest=0.0)
    assert not never.idle_due(1e9)


@pytest.fixture
def motion_on_fake_node() -> Iterator[FakeNode]:
    node = FakeNode("motion", robot="r1", alive=["learner"])
    config = load_config(overrides={"robot": "r1", "motion.idle_rest": 0}, environ={})
    with running(node, lambda stop: run_actuator_service(config, stop, MotionCore, BACKENDS, lambda n, c: node)):
        yield node
    assert node.published(keys.pose("r1"))[-1].reason == "stopping"


def test_the_actuator_process_performs_and_reports_on_a_fake_node(motion_on_fake_node: FakeNode) -> None:
    node = motion_on_fake_node
    assert node.deliver(keys.action("r1"), command(1)) == 1
    (done,) = node.wait_published(keys.done("r1", "motion"))
    assert done == ActuatorDone(robot="r1", step=1, service="motion") and node.steps == {"r1": 1}
    assert node.served == ["r1"]
    assert node.declared == [
        keys.done("*", "motion"),
        keys.pose("*"),
        keys.pose("*"),
        keys.action("*"),
        keys.control("*"),
    ]  # published and served: the pose; a node serving one robot declares that robot's own keys
    assert node.query(keys.pose("r1")).reason == "query"
    node.set_alive("learner", False)  # the learner's token goes: the arms go to rest and say why
    node.wait_published(keys.pose("r1"), count=2)
    assert [p.reason for p in node.published(keys.pose("r1"))] == ["done", "learner lost"]


@contextmanager
def motion_for_robots(**overrides: Any) -> Iterator[FakeNode]:
    node = FakeNode("motion", alive=["learner"])
    config = load_config(overrides={"robots": ["r1", "r2"], **overrides}, environ={})
    with running(node, lambda stop: run_actuator_service(config, stop, MotionCore, BACKENDS, lambda n, c: node)):
        yield node


def for_robot(robot: str, step: int, action=WAVE) -> ActionCommand:
    return msgspec.structs.replace(command(step, action), robot=robot)


def test_two_robots_are_performed_for_each_with_no_safe_state_kept() -> None:
    with motion_for_robots() as node:
        assert node.served == ["r1", "r2"]
        assert node.declared == [keys.done("*", "motion"), keys.action("*")]  # no controls, no pose
        node.deliver(keys.action("r2"), for_robot("r2", 1))
        node.deliver(keys.action("r1"), for_robot("r1", 1))
        node.deliver(keys.action("r1"), for_robot("r1", 2, msgspec.structs.replace(WAVE, id="no_such_action")))
        assert node.wait_published(keys.done("r2", "motion")) == [ActuatorDone(robot="r2", step=1, service="motion")]
        first, refused = node.wait_published(keys.done("r1", "motion"), count=2)
        assert first == ActuatorDone(robot="r1", step=1, service="motion")
        assert (refused.step, refused.ok) == (2, False)
        assert node.steps == {"r2": 1, "r1": 2}
        assert [node.status(r).failed for r in ("r1", "r2")] == [1, 0]
        node.set_alive("learner", False)  # no safe state: nothing to do
        assert node.deliver(keys.action("r3"), for_robot("r3", 1)) == 0  # another process's robot
    assert node.published(keys.pose("r1")) == [] and node.published(keys.pose("r2")) == []


def test_two_robots_whose_action_takes_time_are_performed_one_after_another_on_the_main_thread() -> None:
    with motion_for_robots(**{"motion.options": {"seconds_per_motion": 0.2}}) as node:
        began = time.monotonic()
        node.deliver(keys.action("r1"), for_robot("r1", 1))
        node.deliver(keys.action("r2"), for_robot("r2", 1))
        node.wait_published(keys.done("r2", "motion"))
        assert node.published(keys.done("r1", "motion")) == [ActuatorDone(robot="r1", step=1, service="motion")]
        assert time.monotonic() - began >= 2 * 0.2  # one motion of 0.2 s after the other


def test_several_robots_are_refused_a_device() -> None:
    config = load_config(overrides={"robots": ["r1", "r2"], "motion.backend": "hardware"}, environ={})
    with pytest.raises(BackendError, match="motion serves several robots only with its simulated back-end"):
        run_actuator_service(config, threading.Event(), MotionCore, BACKENDS, lambda n, c: FakeNode(n))
