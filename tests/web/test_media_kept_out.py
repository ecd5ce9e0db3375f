"""A browser body's camera frames (a child's face) stay out of ``manami record`` and ``manami echo``
unless ``--include-media`` asks for them and the participant consented (issue 22, part 3): the frames are the real ones the
avatar page's camera sends, recorded from a real session next to recorders that keep them."""

from __future__ import annotations

import base64
import json
import os
import sys
from pathlib import Path

import pytest

from services.experiments.study import add_participant
from services.testing import ROOT, not_private, umask, wait_until
from services.up.processes import ServiceProcess

#: a real-time session in chromium, recorded twice: 40-90 s on 2 loaded cores
pytestmark = [pytest.mark.browser, pytest.mark.slow, pytest.mark.timeout(240)]


def frames_and_steps(recording: Path) -> tuple[list[bytes], int]:
    """The JPEGs of the camera frames an MCAP file holds, and its number of step records."""
    from mcap.reader import make_reader

    frames, steps = [], 0
    with recording.open("rb") as handle:
        for _schema, _channel, message in make_reader(handle).iter_messages():
            data = json.loads(message.data)
            if data.get("type") == "frame":
                frames.append(base64.b64decode(data["jpeg"]))
            steps += data.get("type") == "step"
    return frames, steps


def test_a_browser_session_is_recorded_and_echoed_without_its_frames_unless_asked(
    body_factory, browser, tmp_path
) -> None:
    body = body_factory("--steps", "3")
    endpoint = f"tcp/127.0.0.1:{body.bus_port}"
    tools: dict[str, ServiceProcess] = {}
    env = {name: value for name, value in os.environ.items() if name != "MANAMI_CONFIG"}
    # the frames are kept only for a participant whose consent gives their recording, and when asked
    study = tmp_path / "study"
    add_participant(study, "S01", consent=("camera", "audio", "emotion", "recording"))
    asked = ("--include-media", "--participant", "S01", "--study", str(study))
    with umask(0o022):
        for name, media in (("kept-out", ()), ("included", asked)):
            recording = tmp_path / "recordings" / f"{name}.mcap"
            tools[f"record {name}"] = ServiceProcess(
                f"record-{name}",
                [sys.executable, "-m", "services.cli", "record", str(recording), "--connect", endpoint, *media],
                log_path=tmp_path / "logs" / f"record-{name}.log",
                cwd=ROOT,
                env=env,
            )
            echoed = open(tmp_path / f"echo-{name}.jsonl", "wb")  # noqa: SIM115 - the process's stdout
            tools[f"echo {name}"] = ServiceProcess(
                f"echo-{name}",
                [sys.executable, "-m", "services.cli", "echo", "**", "--connect", endpoint, *media],
                log_path=tmp_path / "logs" / f"echo-{name}.log",
                stdout=echoed,
                cwd=ROOT,
                env=env,
            )
            echoed.close()  # the child holds its own copy
        try:
            for tool in tools.values():
                wait_until(lambda t=tool: "media" in t.log_text(), 30, f"{tool.name} to listen")
            browser.open(body.avatar)
            body.wait_steps(3)
            wait_until(lambda: body.process.poll() is not None, 60, "manami up to end after 3 steps")
        finally:
            codes = {name: tool.stop() for name, tool in tools.items()}  # SIGTERM: they finish their files
    assert set(codes.values()) == {0}, {name: tools[name].log_text() for name in codes}

    kept_out, steps = frames_and_steps(tmp_path / "recordings" / "kept-out.mcap")
    assert kept_out == [] and steps == 3
    included, steps = frames_and_steps(tmp_path / "recordings" / "included.mcap")
    assert included and steps == 3
    assert all(jpeg.startswith(b"\xff\xd8") for jpeg in included)  # the page's JPEGs themselves
    left_out = tools["record kept-out"].log_text()
    assert "raw media (CameraFrame, MicAudio) is left out; --include-media passes it on" in left_out
    assert "raw-media messages (CameraFrame, MicAudio); --include-media keeps them" in left_out
    assert not_private(tmp_path / "recordings") == []  # a recording is 0600 under umask 022

    for name, holds_frames in (("kept-out", False), ("included", True)):
        lines = (tmp_path / f"echo-{name}.jsonl").read_bytes().splitlines()
        assert sum(b" " in line and b'"type":"step"' in line for line in lines) == 3, name
        assert any(b"/web/frame " in line for line in lines) is holds_frames, name
