"""The avatar page's voice: it plays the action's voice file (``manami voices`` makes them; the web
service serves them) or, when the file is missing, speaks the words with the browser's own speech
synthesis; done when the page says so. The action is the robot's own catalogue entry
(services/common/actuator_service.py); the web service checks each cue against its catalogue too."""

from __future__ import annotations

import itertools
import threading
import time
from typing import ClassVar

import msgspec

from protocol.bus import BusSettings
from protocol.catalogue import Action
from protocol.messages import AvatarCue
from services.common.options import BackendOptions, Positive
from protocol.catalogue import voice_file
from services.common.page_feed import PageBackend


class PageVoiceOptions(BackendOptions, frozen=True):
    """The avatar page's voice's options (``[voice.options]``)."""

    #: folder of the voice files; the web service's ``web.voices_dir`` must be the same
    voices_dir: str = "voices"
    #: seconds the page gets to report a line said
    done_timeout: Positive = 30.0


class BrowserSpeaker(PageBackend):
    """Options (``[voice.options]``, ``PageVoiceOptions``): voices_dir "voices" (the web service's ``web.voices_dir`` must
    be the same folder), done_timeout (s) 30."""

    Options: ClassVar[type[msgspec.Struct]] = PageVoiceOptions
    provided: ClassVar[tuple[str, ...]] = ("bus", "robot")

    def __init__(self, options: PageVoiceOptions, bus: BusSettings | None = None, robot: str = "manami") -> None:
        self.voices_dir = options.voices_dir
        self.done_timeout = options.done_timeout
        self.robot = robot
        super().__init__(bus, robot, ("done",), cue_service="voice")
        self._cues = itertools.count(int(time.time() * 1000) % 10**9)
        self._stop = threading.Event()

    def say(self, action: Action) -> None:
        cue = next(self._cues)
        voice = voice_file(self.voices_dir, action).name if voice_file(self.voices_dir, action).is_file() else ""
        self._stop.clear()
        self.feed.send_cue(
            AvatarCue(robot=self.robot, cue=cue, part="voice", words=action.words, voice=voice, action=action.id)
        )
        done = self.feed.done_for(cue, time.monotonic() + self.done_timeout, self._stop)
        if self._stop.is_set():
            return  # cut short (the service stops): the caller reports the action not done
        if done is None:
            raise RuntimeError(
                f"voice: the avatar page did not report {action.id!r} said within {self.done_timeout:g} s"
            )
        if not done.ok:
            raise RuntimeError(f"voice: the avatar page could not say {action.id!r}: {done.error}")

    def stop(self) -> None:
        """Cut a wait for the page short (from another thread): a stop must not wait out ``done_timeout``."""
        self._stop.set()
        self.feed.interrupt()
