"""``ParkedRequests``: a simulated sense request that comes before its participant response is
answered once, by whichever arrives second, or taken out by its deadline (the thread's choice)."""

from __future__ import annotations

from protocol.messages import Emotion, ParticipantResponse, SenseRequest
from services.common.participant_feed import ParticipantFeed
from services.common.sensor_service import ParkedRequests


def request(robot: str, step: int) -> SenseRequest:
    return SenseRequest(robot=robot, step=step, sensor="talk", timeout=3.0)


def response(robot: str, step: int) -> ParticipantResponse:
    return ParticipantResponse(
        robot=robot, step=step, action="a", talk_seconds=2.5, distance_cm=80.0, emotion=Emotion.HAPPY, engagement=0.5
    )


def parked_for(*robots: str) -> ParkedRequests:
    return ParkedRequests({robot: ParticipantFeed() for robot in robots})


def test_a_response_in_first_lets_the_request_be_answered_at_once() -> None:
    parked = parked_for("r1")
    assert parked.response(response("r1", 1)) is None
    assert parked.request(request("r1", 1), deadline=10.0) is True
    assert parked.expired(now=99.0) == []


def test_a_request_first_is_answered_by_its_response_once_and_no_other_robots() -> None:
    parked = parked_for("r1", "r2")
    first, other = request("r1", 1), request("r2", 1)
    assert parked.request(first, deadline=10.0) is False and parked.request(other, deadline=10.0) is False
    assert parked.response(response("r1", 2)) is None  # another step's response answers nothing
    assert parked.response(response("r1", 1)) is first
    assert parked.response(response("r1", 1)) is None  # answered once
    assert parked.feeds["r1"].has(1) and parked.feeds["r1"].has(2) and not parked.feeds["r2"].has(1)
    assert [p.request for p in parked.expired(now=10.0)] == [other]  # r1's was answered: not taken out again


def test_a_request_taken_out_by_its_deadline_is_not_answered_by_a_late_response() -> None:
    parked = parked_for("r1")
    waiting = request("r1", 4)
    parked.request(waiting, deadline=0.05)
    assert parked.expired(now=0.04) == []
    assert parked.expired(now=0.05) == [(0.05, waiting)] and parked.expired(now=1.0) == []
    assert parked.response(response("r1", 4)) is None  # whoever took it out answers it (the response is kept)
    assert parked.feeds["r1"].has(4)
