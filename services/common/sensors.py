"""What every back-end of a sensor or an actuator offers, whatever the hardware behind it.

A sensor back-end answers one request per step and may take its time (a person talks for up to
a minute); it returns ``None`` when it has no fresh reading by ``timeout`` seconds. Back-ends are
context managers: ``__enter__`` opens the device (and calibrates), ``__exit__`` releases it.

How a service constructs its back-end (services.common.service.make_backend): the class comes from
the service's registry ``services/<service>/backends/__init__.py`` (``BACKENDS = {name:
"module:Class"}``) through ``services.common.backends.load_backend`` (config ``[<service>] backend``,
then ``$MANAMI_<SERVICE>_BACKEND``, then ``"simulated"``), and is called as ``cls(options,
**provided)``: ``options`` is the ``[<service>.options]`` table of the config file read as the
class's ``Options`` struct (services.common.options); ``provided`` are what the service can hand a
back-end, passed only when the class names that keyword in its ``provided``. Today that is ``participant``: a ``ParticipantFeed`` (services.common.participant_feed) of the
simulated participant's responses, which the simulated sensor back-ends read; and ``bus`` (the
service's ``BusSettings``) with ``robot``, from which the browser back-ends open their own session
to hear the avatar page (services.common.page_feed). An option the struct
does not name, or a wrong value, stops the start with an error naming it (docs/adding-a-backend.md).
"""

from __future__ import annotations

from types import TracebackType
from typing import Protocol, runtime_checkable

from protocol.catalogue import Action, Motion
from protocol.messages import Emotion


@runtime_checkable
class Device(Protocol):
    def __enter__(self) -> Device: ...

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None
    ) -> None: ...


@runtime_checkable
class TalkSensor(Device, Protocol):
    """audio: how long the person talked after the action, in seconds (measured in 3 s windows)."""

    def talk_seconds(self, step: int, timeout: float) -> float | None: ...


@runtime_checkable
class DistanceSensor(Device, Protocol):
    """range: distance to the person in cm, a fresh reading taken now."""

    def distance_cm(self, step: int, timeout: float) -> float | None: ...


@runtime_checkable
class EmotionSensor(Device, Protocol):
    """vision: the person's facial emotion in a frame taken now; ``Emotion.NO_FACE`` when none."""

    def emotion(self, step: int, timeout: float) -> Emotion | None: ...


@runtime_checkable
class Arms(Device, Protocol):
    """motion: perform a motion (blocks until done; ``stop`` from another thread cuts it short),
    return the arms to rest, and tell where they are (degrees raised; ``None``: not driven)."""

    def perform(self, motion: Motion) -> None: ...

    def stop(self) -> None: ...

    def rest(self) -> None: ...

    def angles(self) -> tuple[float | None, float | None]: ...


@runtime_checkable
class Speaker(Device, Protocol):
    """voice: say an action's words (plays its voice file; blocks until done)."""

    def say(self, action: Action) -> None: ...
