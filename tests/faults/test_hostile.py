"""The "hostile" fault scenario for real: a running robot fuzzed on every key while a session runs."""

from __future__ import annotations

import re

import pytest

from protocol.messages import Emotion, ParticipantResponse
from services.faults.hostile import LISTENED, QUICK, _check_log, run
from services.learner.algorithms import make_learner
from services.learner.params import LearnerParams
from services.learner.step import settle_step


@pytest.mark.slow
@pytest.mark.process
def test_a_robot_fuzzed_on_every_key_rejects_and_counts_everything_and_keeps_learning(tmp_path) -> None:
    report = run(tmp_path, quick=True)
    assert report.name == "hostile"
    # every key's fuzz, its oversized messages and a flood timed, not counted (fewer on a loaded machine)
    flood = int(re.search(r"a flood of (\d+) in", report.notes)[1])
    assert flood > 0
    assert (
        report.bad_inputs_tried == len(LISTENED) * (QUICK.per_key + QUICK.huge_per_key + len(QUICK.oversized)) + flood
    )
    assert report.bad_inputs_rejected == report.bad_inputs_tried, report.notes
    assert report.faults_injected > report.bad_inputs_tried  # and the stale readings and hostile queries
    assert report.steps_completed >= 10
    assert (report.steps_lost, report.steps_duplicated) == (0, 0)
    assert report.notes.endswith("problems: none"), report.notes


def test_the_log_check_uses_the_configured_rewards() -> None:
    """A session run with its own reward table is checked against that table, not the default one."""
    params = LearnerParams(rewards=(-4.0, -1.0, 2.0, 8.0))
    learner = make_learner("frac", params=params, seed=0)
    records = [settle_step(learner, learner.choose(), 9.5, 40.0, Emotion.HAPPY) for _ in range(3)]
    assert [r.reward for r in records] == [8.0, 8.0, 8.0]  # score 2 + 1 + 2 = 5: S' = 3
    heard = {
        r.step: ParticipantResponse(
            robot="manami",
            step=r.step,
            action=r.action,
            talk_seconds=9.5,
            distance_cm=40.0,
            emotion=Emotion.HAPPY,
            engagement=0.9,
        )
        for r in records
    }
    problems: list[str] = []
    _check_log(records, heard, problems, params)
    assert problems == []
    _check_log(records, heard, problems, LearnerParams())  # the default table gives +10 for S' = 3
    assert len(problems) == 3 and "do not follow from its readings" in problems[0]


def test_the_hostile_gets_go_to_every_queryable_of_the_service_table() -> None:
    from services.faults.hostile import answered

    assert sorted(answered()) == sorted(
        [f"{service}/status" for service in ("learner", "audio", "range", "vision", "motion", "voice", "participant")]
        + ["motion/pose", "participant/response", "learner/tables"]
    )
