"""A participant's consent scopes, and what the robot does with them. Pure: no bus, no files.

Four scopes, each given or not (``participant.json``'s ``consent``, ``manami participants``):

- ``camera``: the camera is on for them (the hardware vision's camera; the avatar page's camera,
  whose frames also give the browser body's distance);
- ``audio``: the microphone is on for them;
- ``emotion``: their facial emotion is inferred (the vision service); needs ``camera``;
- ``recording``: their raw media (camera frames) may be kept or shown by ``manami record``,
  ``echo`` and ``foxglove`` when the command also asks (``--include-media``).

The default is none of them: a child's consent is what their parents signed, never assumed, so the
experimenter states every scope. Without ``audio`` nobody is run on the robot: the talk term is
the main reward (``session_plan``). Without ``emotion`` (or ``camera``) the vision service is not
started and the emotion term is 0, logged as not sensed (StepRecord ``not_sensed``), not as
degraded. A session with no participant (``manami up`` by hand, a rehearsal, a simulated person)
has no consent record and senses everything, as before.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Literal, get_args

Scope = Literal["camera", "audio", "emotion", "recording"]
#: every scope, in the order they are shown
SCOPES: tuple[Scope, ...] = get_args(Scope)
#: what each scope lets the robot do, for help texts and the README
MEANING: dict[Scope, str] = {
    "camera": "the camera is on (vision's camera, the avatar page's camera)",
    "audio": "the microphone is on (talk length)",
    "emotion": "facial emotion is inferred (the vision service; needs camera)",
    "recording": "raw media (camera frames) may be recorded or shown, with --include-media",
}


class ConsentError(ValueError):
    """Consent scopes that cannot be (an unknown name, emotion without camera), or a run they forbid."""


def parse_scopes(text: str) -> tuple[Scope, ...]:
    """``"camera,audio"`` (or ``all``, or ``none``) as scopes in ``SCOPES`` order; a bad name is one line."""
    names = [name.strip().lower() for name in text.split(",") if name.strip()]
    if names == ["all"]:
        return SCOPES
    if names == ["none"]:
        return ()
    unknown = [name for name in names if name not in SCOPES]
    if unknown or not names:
        raise ConsentError(
            f"consent {text!r}: {', '.join(map(repr, unknown)) or 'no scope'} is not a scope; "
            f"give some of {', '.join(SCOPES)} (comma-separated), or all, or none"
        )
    return ordered(names)


def scopes_argument(text: str) -> tuple[Scope, ...]:
    """``parse_scopes`` for argparse: its one line as the flag's error."""
    try:
        return parse_scopes(text)
    except ConsentError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def ordered(scopes: Iterable[str]) -> tuple[Scope, ...]:
    """``scopes`` once each, in ``SCOPES`` order."""
    given = set(scopes)
    return tuple(scope for scope in SCOPES if scope in given)


def change_scopes(
    current: Iterable[Scope], grant: Iterable[Scope] = (), withdraw: Iterable[Scope] = ()
) -> tuple[Scope, ...]:
    """``current`` with ``grant`` added and ``withdraw`` taken away (a scope in both is withdrawn:
    ``all`` less ``recording``); checked (``check_scopes``)."""
    return check_scopes((set(current) | set(grant)) - set(withdraw))


def check_scopes(scopes: Iterable[Scope]) -> tuple[Scope, ...]:
    """The scopes in order, refused when they contradict each other (emotion from no camera)."""
    result = ordered(scopes)
    if "emotion" in result and "camera" not in result:
        raise ConsentError("consent: emotion inference needs the camera; give camera too, or leave emotion out")
    return result


def describe(scopes: Iterable[Scope]) -> str:
    """``camera, audio`` or ``none``: for ``experiment status`` and the commands' lines."""
    given = ordered(scopes)
    return ",".join(given) if given else "none"


@dataclass(frozen=True)
class SessionPlan:
    """What a session on the robot does for one participant's consent (``session_plan``)."""

    #: sensors of the step left out: their term is 0, logged in ``not_sensed``, not degraded
    not_sensed: tuple[str, ...]
    #: services not started (their only sensor is left out)
    left_out: tuple[str, ...]
    camera: bool
    microphone: bool

    def describe(self) -> str:
        """One line for ``manami up``'s output."""
        if not self.not_sensed:
            return "every sensor is on"
        stopped = f" ({', '.join(self.left_out)} not started)" if self.left_out else ""
        return f"not sensed: {', '.join(self.not_sensed)}{stopped}; camera {'on' if self.camera else 'off'}"


def session_plan(scopes: Iterable[Scope], camera_gives_distance: bool = False) -> SessionPlan:
    """The sensors and services of a session with this consent, or ConsentError for one that cannot run.

    ``camera_gives_distance``: the range service reads the camera (the browser body's back-end
    estimates distance from the face in the page's frames), so no camera is no distance either.
    """
    given = set(check_scopes(scopes))
    if "audio" not in given:
        raise ConsentError(
            "no consent to audio: the talk length is the main reward, so this participant cannot be run on the "
            "robot (record their consent with `manami participants consent P --consent audio,...` if they gave it)"
        )
    camera = "camera" in given
    not_sensed: list[str] = []
    left_out: list[str] = []
    if not (camera and "emotion" in given):
        not_sensed.append("emotion")
        left_out.append("vision")
    if not camera and camera_gives_distance:
        not_sensed.insert(0, "distance")
        left_out.insert(0, "range")
    return SessionPlan(tuple(not_sensed), tuple(left_out), camera=camera, microphone=True)


def media_decision(include_media: bool, scopes: Iterable[Scope] | None, participant: str | None) -> str | None:
    """Why raw media may not pass a tool (``record``, ``echo``, ``foxglove``), else None: both the
    command asks (``include_media``) and the participant consented to ``recording``. ``scopes``
    None: the participant is not in the study."""
    if not include_media:
        return "raw media is left out unless --include-media is given"
    if participant is None:
        return (
            "--include-media needs --participant P (and --study DIR): raw media passes only for a participant "
            "who consented to its recording"
        )
    if scopes is None:
        return f"--participant {participant}: not in the study (no participant.json); add them with consent first"
    if "recording" not in set(scopes):
        return (
            f"--include-media: {participant} did not consent to the recording of media (consent: "
            f"{describe(scopes)}); nothing of it is kept or shown"
        )
    return None
