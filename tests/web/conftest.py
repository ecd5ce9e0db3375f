"""A browser body for tests: ``manami up --body browser`` as a real process tree, and a real
headless Chromium (Debian's, driven by Playwright; it never downloads one) whose camera is a y4m
of scikit-image's astronaut and whose microphone is a real labelled conversation (services/web/fake_media.py)."""

from __future__ import annotations

import os
import queue
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from services.testing import ROOT, log_tails, wait_until
from services.up.processes import free_port
from services.audio.speech_sample import conversation_wav
from services.web.fake_media import astronaut_frame, chromium_with_fake_media, write_y4m


class Media:
    def __init__(self, folder: Path) -> None:
        folder.mkdir(parents=True, exist_ok=True)
        self.video = write_y4m(folder / "astronaut.y4m", astronaut_frame())
        self.audio = folder / "conversation.wav"
        self.turns = conversation_wav(self.audio)  # its labelled speech, (start, end) in s


@pytest.fixture(scope="session")
def media(tmp_path_factory: pytest.TempPathFactory) -> Media:
    return Media(tmp_path_factory.mktemp("media"))


class Browser:
    """One Chromium with the fake camera and microphone; ``open(url)`` gives a page."""

    def __init__(self, playwright, media: Media, profile: Path) -> None:
        self.context = chromium_with_fake_media(playwright, profile, media.video, media.audio)

    def open(self, url: str):  # noqa: ANN201 - a playwright Page
        page = self.context.new_page()
        page.goto(url)
        return page

    def close(self) -> None:
        self.context.close()


@pytest.fixture
def browser(media: Media, tmp_path: Path) -> Iterator[Browser]:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        chromium = Browser(playwright, media, tmp_path / "chromium-profile")
        try:
            yield chromium
        finally:
            chromium.close()


#: short deadlines and quick arms, so a step that waits for a closed page costs seconds
BODY_SETTINGS = {
    "motion.options.beat_seconds": "0.05",
    "learner.deadlines.actuators": "6.0",
    "learner.deadlines.talk": "20.0",
    "learner.deadlines.distance": "3.0",
    "learner.deadlines.emotion": "6.0",
    "learner.deadlines.grace": "0.5",
    "learner.durable": "false",
}


class BrowserBody:
    """``manami up --body browser`` on free loopback ports; its stdout lines are collected."""

    def __init__(self, folder: Path, *args: str, **settings: str) -> None:
        self.data = folder / "data"
        self.web_port, self.bus_port = free_port(), free_port()
        fields = dict(BODY_SETTINGS, **settings)
        fields["web.listen"] = f'"127.0.0.1:{self.web_port}"'
        argv = [
            sys.executable,
            "-m",
            "services.cli",
            "up",
            "--body",
            "browser",
            "--data",
            str(self.data),
            "--listen",
            f"tcp/127.0.0.1:{self.bus_port}",
            *args,
        ]
        for name, value in fields.items():
            argv += ["--set", f"{name}={value}"]
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        env.pop("MANAMI_CONFIG", None)
        self.process = subprocess.Popen(
            argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT, env=env
        )
        self.lines: list[str] = []
        self._lines: queue.Queue[str] = queue.Queue()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        self.avatar = self.wait_line("avatar: ").split()[1]
        self.console = self.wait_line("console: ").split()[1]

    def _read(self) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            self.lines.append(line.rstrip("\n"))

    def wait_line(self, text: str, timeout: float = 60, after: int = 0) -> str:
        def found() -> str | None:
            if self.process.poll() is not None and not any(text in line for line in self.lines[after:]):
                raise AssertionError(f"manami up exited with {self.process.returncode}:\n" + "\n".join(self.lines))
            return next((line for line in self.lines[after:] if text in line), None)

        return wait_until(found, timeout, f"a line with {text!r} from manami up")

    def wait_web(self) -> None:
        import socket

        def listening() -> bool:
            with socket.socket() as probe:
                return probe.connect_ex(("127.0.0.1", self.web_port)) == 0

        wait_until(listening, 30, "the web service to listen")

    def steps(self):  # noqa: ANN201 - list[StepRecord]
        from protocol.steplog import read_steps

        path = self.data / "steps-frac.jsonl"
        try:
            return list(read_steps(path)) if path.exists() else []
        except Exception:  # a line being written: read again at the next poll
            return []

    def wait_steps(self, count: int, timeout: float = 120) -> list:
        return wait_until(lambda: len(self.steps()) >= count and self.steps(), timeout, f"{count} steps")

    def log(self, service: str) -> str:
        path = self.data / "logs" / f"{service}.log"
        return path.read_text(errors="replace") if path.exists() else ""

    def report(self, lines: int = 40) -> str:
        """What manami up printed and the last ``lines`` of each service's log, for a failed test."""
        output = "\n".join([f"----- manami up's output (last {lines} lines) -----", *self.lines[-lines:]])
        return output + "\n" + log_tails(sorted((self.data / "logs").glob("*.log")), self.data, lines)

    def stop(self) -> int:
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(30)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        self._reader.join(5)
        if self.process.stdout is not None:
            self.process.stdout.close()
        return self.process.returncode


@pytest.fixture
def body_factory(tmp_path: Path, on_failure: list[Callable[[], str]]) -> Iterator:
    started: list[BrowserBody] = []

    def start(*args: str, **settings: str) -> BrowserBody:
        body = BrowserBody(tmp_path / f"body{len(started)}", *args, **settings)
        started.append(body)
        on_failure.append(body.report)
        body.wait_web()
        return body

    try:
        yield start
    finally:
        for body in started:
            body.stop()
