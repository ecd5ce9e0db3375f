"""The browser body in a real headless Chromium: ``manami up --body browser`` learns from the
astronaut's face and a real conversation through the avatar page, the console shows it and steers
it, and a page that goes away mid-step costs degraded steps, never a stall."""

from __future__ import annotations

import os
import re
import shutil
import urllib.error
import urllib.request
from pathlib import Path

import pytest

from protocol.messages import Emotion
from services.audio.talk import TalkRule, talk_from_labels
from services.learner.persistence import load_learner
from services.range.backends.browser import RANGE_ERROR
from services.testing import ROOT, paused_before, wait_until

#: real-time sessions in chromium that wait out the learner's deadlines: 40-120 s each on 2 loaded cores
pytestmark = [pytest.mark.slow, pytest.mark.browser, pytest.mark.timeout(300)]

#: the known case of the range estimate (docs/browser.md, "Meet manami in your browser"): the astronaut's
#: cheek-to-cheek width measured by hand on the 640 x 480 frame, 83 px, with an adult's 13 cm at
#: a 60-degree camera's 554 px focal length
KNOWN_DISTANCE_CM = 554.3 * 13.0 / 83
WINDOW = 3.0
#: long deadlines, for a test that waits for none to pass and wants every step whole on a loaded machine
LONG_DEADLINES = {
    "learner.deadlines.actuators": "30.0",
    "learner.deadlines.distance": "10.0",
    "learner.deadlines.emotion": "15.0",
}
SCREENSHOTS = ROOT / "docs" / "web"


def save_screenshot(page, name: str, tmp_path: Path) -> None:
    """Every run makes the screenshot; MANAMI_SCREENSHOTS=1 also puts it in docs/web for the README and docs/browser.md."""
    shot = tmp_path / name
    page.screenshot(path=str(shot), full_page=True)
    assert shot.stat().st_size > 10_000  # a rendered page, not a blank one
    if os.environ.get("MANAMI_SCREENSHOTS") == "1":
        SCREENSHOTS.mkdir(parents=True, exist_ok=True)
        shutil.copy(shot, SCREENSHOTS / name)


def test_three_steps_learned_from_the_browsers_camera_and_microphone(body_factory, browser, media, tmp_path) -> None:
    # nothing here waits for a deadline to pass: long ones, so a loaded machine's slow page still makes
    # whole steps (with the short ones, a voice line at load 23 once missed its 6 s)
    body = body_factory("--steps", "3", **LONG_DEADLINES)
    body.wait_line("waiting for a browser")
    assert body.steps() == []  # no page, no session
    assert re.fullmatch(r"http://127\.0\.0\.1:\d+/console\?token=[0-9a-f]{32}", body.console)
    console = browser.open(body.console)
    avatar = browser.open(body.avatar)
    body.wait_steps(2)
    # mid-session, step 3 being presented: the pages as a participant and an experimenter see them
    wait_until(lambda: avatar.inner_text("#bubble").strip(), 30, "the avatar to say step 3's line")
    # the page shows the camera and the microphone in use (their tracks are live)
    assert avatar.evaluate("[...document.querySelectorAll('#in-use [data-on]')].map(e => e.textContent)") == [
        "camera on",
        "microphone on",
    ]
    save_screenshot(avatar, "avatar.png", tmp_path)
    save_screenshot(console, "console.png", tmp_path)
    records = body.wait_steps(3)
    wait_until(lambda: body.process.poll() is not None, 60, "manami up to end after 3 steps")
    assert body.process.returncode == 0, "\n".join(body.lines)

    assert all(r.emotion is Emotion.HAPPY for r in records), records
    assert all(abs(r.distance_cm - KNOWN_DISTANCE_CM) <= RANGE_ERROR * KNOWN_DISTANCE_CM for r in records), records
    # the conversation plays once, from when the page opened the microphone, and Silero VAD hears the
    # page's sound: each step's talk is what the labels give from where in that sound it listened
    # (its log says), within one window; step 1 hears the conversation, the later ones the silence after it
    audio_log = body.log("audio")
    assert "talk by Silero VAD" in audio_log
    began = {
        int(step): float(at)
        for step, at in re.findall(r"step (\d+): heard the page's sound from ([\d.]+) s", audio_log)
    }
    expected = [talk_from_labels(media.turns, began[r.step], TalkRule()) for r in records]
    assert all(abs(r.talk_seconds - talk) <= WINDOW for r, talk in zip(records, expected)), (records, began)
    assert records[0].talk_seconds > 0 and [r.talk_seconds for r in records[1:]] == [0.0, 0.0], (records, began)
    assert not any(r.degraded or r.missing_actuators for r in records), records

    # the console shows the same steps, from its DOM
    wait_until(lambda: console.evaluate("document.body.dataset.step") == "3", 10, "the console to show step 3")
    shown = console.evaluate("window.manamiConsole.shown")
    assert [s["step"] for s in shown][-3:] == [1, 2, 3]
    assert [(s["talk"], s["distance"], s["emotion"]) for s in shown[-3:]] == [
        (r.talk_seconds, r.distance_cm, str(r.emotion)) for r in records
    ]
    assert console.inner_text("#emotion") == "happy"
    assert console.inner_text("#action") == records[-1].action
    state = load_learner(body.data / "learner-frac.json")
    q_cells = console.eval_on_selector_all("#q td", "cells => cells.map(c => Number(c.textContent))")
    assert q_cells == pytest.approx([round(v, 2) for v in state.q.ravel().tolist()], abs=0.006)


def test_console_controls_pause_resume_marker_stop_and_its_token(body_factory, browser) -> None:
    body = body_factory()
    base = body.console.split("?")[0]
    for url in (base, base + "?token=wrong"):
        with pytest.raises(urllib.error.HTTPError) as refused:
            urllib.request.urlopen(url, timeout=10)
        assert refused.value.code == 403
    wrong = browser.open(base + "?token=wrong")
    assert "needs its token" in wrong.inner_text("body")
    console = browser.open(body.console)
    browser.open(body.avatar)
    body.wait_steps(1)

    console.click("#pause")
    heard_line = body.wait_line("control: pause from console")
    paused = int(re.search(r"paused before step (\d+)", body.wait_line("paused before step")).group(1))
    assert paused == paused_before(heard_line)  # the step under way completed; no new one began
    heard = paused - 1  # the steps logged when it paused
    console.fill("#note", "the participant sneezed")
    console.click("#marker")
    body.wait_line("control: marker 'the participant sneezed'")
    console.fill("#note", "child's name: Aiko T., age 4")  # personal data: kept, and warned about
    console.click("#marker")
    body.wait_line("personal data (a name, an age)")
    assert len(body.steps()) == heard
    wait_until(lambda: console.inner_text("#mode") == "paused", 10, "the console to show the pause")

    console.click("#resume")
    records = body.wait_steps(heard + 1)
    assert [m.note for m in records[heard].markers] == ["the participant sneezed", "child's name: Aiko T., age 4"]
    flagged = wait_until(lambda: console.query_selector_all("#markers .warning"), 10, "the console to flag a marker")
    assert len(flagged) == 1 and "personal data (a name, an age)" in flagged[0].get_attribute("title")
    assert "personal data (a name, an age)" in body.log("web")
    console.click("#stop")
    wait_until(lambda: body.process.poll() is not None, 90, "manami up to end after stop")
    assert body.process.returncode == 0, "\n".join(body.lines)
    final = body.steps()
    assert load_learner(body.data / "learner-frac.json").step == final[-1].step
    assert f"stopped by the operator after step {final[-1].step}" in "\n".join(body.lines)


#: a page frozen this long (its main thread busy) misses a whole step's deadlines, then comes back
FREEZE_SECONDS = 25


def test_a_closed_page_is_waited_for_no_step_learned_and_the_session_goes_on_once_it_is_back(
    body_factory, browser
) -> None:
    """Nobody there: the page closed (its token gone) is no -5 a step but a wait, the step under way
    undone; the page opened again, the session goes on with whole steps. The learner logs both."""
    body = body_factory()
    avatar = browser.open(body.avatar)
    body.wait_steps(1)
    avatar.close()  # mid-step: step 2 has begun or is about to
    wait_until(lambda: "the avatar page is closed" in body.log("learner"), 60, "the learner to wait for the page")
    waiting = len(body.steps())
    assert body.process.poll() is None
    browser.open(body.avatar)
    wait_until(lambda: len(body.steps()) > waiting, 120, "a step with the reopened page")
    records = body.steps()
    empty_room = [r for r in records if {"audio", "range", "vision"} <= set(r.degraded_sensors)]
    assert not empty_room, empty_room  # no step learned with every sensor missing
    assert records[waiting].emotion is Emotion.HAPPY  # the face seen again
    assert "the robot is back after" in body.log("learner")
    assert body.stop() in (0, 130)


def test_a_frozen_page_is_no_step_learned_without_a_reading_and_is_used_again_once_back(body_factory, browser) -> None:
    """The socket stays open (the page's token stays), nothing is sent nor read: never a stall, and
    never a step learned with no reading at all (that is nobody there: the learner waits, asking
    range and vision); once the page runs again the steps are whole."""
    body = body_factory()
    avatar = browser.open(body.avatar)
    body.wait_steps(1)
    avatar.evaluate(
        f"setTimeout(() => {{ const end = Date.now() + {FREEZE_SECONDS * 1000}; while (Date.now() < end) {{}} }}, 0)"
    )
    frozen_at = len(body.steps())
    # the step under way misses the frozen page: degraded (a reading came before or after the freeze),
    # or, with none at all, not learned, the learner waiting until a probe sees the face again
    wait_until(
        lambda: (
            [r for r in body.steps()[frozen_at:] if r.degraded or r.missing_actuators]
            or "nobody is there (every sensor gave no reading" in body.log("learner")
        ),
        90,
        "a degraded step or a wait for someone",
    )
    assert body.process.poll() is None  # no stall, no crash: the session goes on
    count = len(body.steps())
    again = wait_until(
        lambda: [r for r in body.steps()[count:] if not r.degraded and not r.missing_actuators],
        120,
        "a whole step with the page running again",
    )
    assert again[0].emotion is Emotion.HAPPY
    empty_room = [r for r in body.steps() if {"audio", "range", "vision"} <= set(r.degraded_sensors)]
    assert not empty_room, empty_room
    assert body.stop() in (0, 130)


@pytest.mark.process
@pytest.mark.browser
def test_the_voice_waiting_for_a_closed_page_ends_at_once_on_the_stop_with_exit_code_0(body_factory, browser) -> None:
    """The avatar page closed while it says an action: the voice service waits (up to its done_timeout,
    30 s) for the page's word on it. A stop then must cut that wait short, not wait for manami up's
    SIGKILL (5 s)."""
    import json
    import time

    from services.testing import BusRobots

    body = body_factory()
    robot = next(line for line in body.lines if line.startswith("manami up:")).split(" for robot ")[1].split(",")[0]
    with BusRobots(f"tcp/127.0.0.1:{body.bus_port}") as heard:
        avatar = browser.open(body.avatar)
        body.wait_steps(1)
        # step 2's action: the page is saying it (seconds of speech) when it closes, so it never says it done
        wait_until(lambda: any(a.step == 2 for a in heard.heard(robot)[0]), 60, "step 2's action")
        avatar.close()
        wait_until(lambda: "the avatar page is closed" in body.log("learner"), 60, "the learner to wait for the page")
        asked = time.monotonic()
        code = body.stop()
        took = time.monotonic() - asked
    summary = json.loads((body.data / "session-summary.json").read_text())
    assert code == 0 and summary["exit_codes"]["voice"] == 0, (summary, "\n".join(body.lines))
    assert "of SIGTERM (up.stop_timeout)" not in "\n".join(body.lines)
    assert "voice: step 2 cut short: " in body.log("voice")  # it was waiting for the page, and was cut short
    assert took < 5.0, took  # under up.stop_timeout: nothing waited for the SIGKILL
