"""What ``manami up``'s session summary says of the senses: the back-end each sensor service named in
its log during this session, read back from the logs (which hold every session before it too)."""

from __future__ import annotations

from services.common.sensor_service import BACKEND_SAID, backend_said
from services.up.command import log_sizes, senses_said

STAMP = "2026-12-20 20:30:00,000 services.common.sensor_service INFO: "


def test_the_summary_names_the_back_ends_of_this_session_only(tmp_path) -> None:
    logs = tmp_path / "logs"
    logs.mkdir()
    (logs / "audio.log").write_text(f"{STAMP}audio{BACKEND_SAID}WAV file old.wav; talk by the energy rule\n")
    before = log_sizes(logs, ["audio", "range", "vision", "motion"])
    assert before == {"audio": len((logs / "audio.log").read_bytes()), "range": 0, "vision": 0, "motion": 0}
    with (logs / "audio.log").open("a") as log:
        log.write(f"{STAMP}audio up for robot manami\n{STAMP}audio{BACKEND_SAID}microphone; talk by Silero VAD\n")
    (logs / "vision.log").write_text(f"{STAMP}vision{BACKEND_SAID}the light model (sha256 0123456789ab)\n")
    (logs / "range.log").write_text(f"{STAMP}range up for robot manami\n")  # a back-end that says nothing of itself
    assert senses_said(logs, before) == {
        "audio": "microphone; talk by Silero VAD",
        "vision": "the light model (sha256 0123456789ab)",
    }


def test_a_restarted_service_is_named_by_its_last_start() -> None:
    text = f"{STAMP}audio{BACKEND_SAID}first\nunrelated audio line\n{STAMP}audio{BACKEND_SAID}second \n"
    assert backend_said("audio", text) == "second"
    assert backend_said("vision", text) is None
