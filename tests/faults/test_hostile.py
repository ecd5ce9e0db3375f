"""The "hostile" fault scenario for real: a running robot fuzzed on every key while a session runs."""

from __future__ import annotations

import pytest

from services.faults.hostile import run


@pytest.mark.slow
def test_a_robot_fuzzed_on_every_key_rejects_and_counts_everything_and_keeps_learning(tmp_path) -> None:
    report = run(tmp_path, quick=True)
    assert report.name == "hostile"
    assert report.bad_inputs_tried >= 5000
    assert report.bad_inputs_rejected == report.bad_inputs_tried, report.notes
    assert report.faults_injected > report.bad_inputs_tried  # and the stale readings and hostile queries
    assert report.steps_completed >= 10
    assert (report.steps_lost, report.steps_duplicated) == (0, 0)
    assert report.notes.endswith("problems: none"), report.notes
