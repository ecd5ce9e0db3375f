"""Typed messages. Every message is a frozen, tagged ``msgspec.Struct``.

Schema evolution: append fields with defaults; never change an existing field's type.
"""

from __future__ import annotations

import enum
import re
from typing import Annotated, ClassVar, Literal, get_args

import msgspec

from protocol.catalogue import Action


class Emotion(enum.StrEnum):
    """Facial emotion labels as DeepFace names them, plus ``no_face`` for "not detected"."""

    ANGRY = "angry"
    SAD = "sad"
    FEAR = "fear"
    DISGUST = "disgust"
    NO_FACE = "no_face"
    NEUTRAL = "neutral"
    SURPRISE = "surprise"
    HAPPY = "happy"


EMOTIONS: tuple[Emotion, ...] = tuple(Emotion)

SCHEMA_VERSION = 1


class Sensitivity(enum.StrEnum):
    """What a message type carries of the person in front of the robot: its ``sensitivity`` tag.

    ``RAW_MEDIA`` is the person's face or voice itself (a camera frame, the avatar page's sound): it
    stays on the robot. The tools that show or keep what goes over the bus (``manami
    record``, ``echo``, ``foxglove``) leave it out unless asked with ``--include-media``. ``DERIVED``
    is everything else: readings, labels and numbers derived on the robot, commands, steps.
    """

    DERIVED = "derived"
    RAW_MEDIA = "raw_media"


class Message(msgspec.Struct, frozen=True, tag_field="type", kw_only=True, forbid_unknown_fields=False):
    """Base of every bus message: the tag names the type, ``schema`` its version."""

    #: what the type carries of the person (a class constant, not a field: never on the wire)
    sensitivity: ClassVar[Sensitivity] = Sensitivity.DERIVED
    schema: int = SCHEMA_VERSION


class Marker(msgspec.Struct, frozen=True, kw_only=True):
    """An operator's note (a ``marker`` ControlCommand), kept in the record of the step it fell in."""

    time: float  # the operator's wall-clock time (the command's ``time``, else when the learner heard it)
    note: str
    source: str = ""


class StepRecord(Message, frozen=True, tag="step"):
    """Everything that happened in one interaction step (log line, monitor, replay)."""

    robot: str
    algorithm: str
    step: int
    state: int
    category: int
    action: str
    talk_seconds: float | None
    distance_cm: float | None
    emotion: Emotion | None
    score: float
    next_state: int
    reward: float
    forgot: bool
    degraded: bool
    time: float
    degraded_sensors: tuple[str, ...] = ()
    missing_actuators: tuple[str, ...] = ()  # motion/voice that did not report done by the deadline
    #: the readings of sensors with no field of their own above (a sensor added to protocol/sensors.py)
    readings: dict[str, float | str | bool | None] = {}
    #: operator markers heard during this step (or while paused before it)
    markers: tuple[Marker, ...] = ()
    #: sensors this session does not ask (the participant did not consent: services/common/consent.py):
    #: their term is 0 and the step is not degraded. Unset (left out of the log line and the payload)
    #: when every sensor is asked, so such a session's log is byte for byte what it was before
    not_sensed: tuple[str, ...] | msgspec.UnsetType = msgspec.UNSET


# --- bus messages -------------------------------------------------------------------------------
# Every message names the robot and the step it belongs to. Range limits are msgspec constraints,
# checked when a payload is decoded (protocol.codec.decode_checked); a payload outside them is
# dropped by the receiver, never raised into a service.

#: the one rule for a robot id, wherever one comes from: the config's ``robot`` and ``robots``, every
#: message's ``robot``, a key's robot segment (``keys.robot_of_key``). An id names a key segment and a
#: folder under ``learner.data``, so 1 to 64 letters, digits, ``_`` or ``-`` and nothing else
#: (``(?!\n)``: Python's ``$`` alone also matches before a final newline)
ROBOT_ID_PATTERN = r"^[A-Za-z0-9_-]{1,64}(?!\n)$"
ROBOT_ID_RULE = "1 to 64 letters, digits, '_' or '-'"
RobotId = Annotated[str, msgspec.Meta(pattern=ROBOT_ID_PATTERN)]
_ROBOT_ID = re.compile(ROBOT_ID_PATTERN)


def is_robot_id(text: str) -> bool:
    """Whether ``text`` is a robot id (``RobotId``'s rule, ``ROBOT_ID_RULE``)."""
    return _ROBOT_ID.search(text) is not None


#: a step a second for 30 years; a larger step number is refused, so one absurd message cannot
#: push a receiver's idea of "the latest step" out of reach of the real session
MAX_STEP = 10**9
StepNumber = Annotated[int, msgspec.Meta(ge=0, le=MAX_STEP)]
#: the step of a sense request that asks for no step: is anyone there? (the learner's presence probe,
#: services/learner/presence.py; no step has this number, steps count from 1)
PROBE_STEP = 0
Seconds = Annotated[float, msgspec.Meta(ge=0, le=86400)]
Centimetres = Annotated[float, msgspec.Meta(ge=0, le=10000)]
#: the sensors of protocol/sensors.py's table (a new sensor is added there and here)
Sensor = Literal["talk", "distance", "emotion"]


class ActionCommand(Message, frozen=True, tag="action"):
    """learner -> motion, voice, participant: perform this action now (step N begins)."""

    robot: RobotId
    step: StepNumber
    category: Annotated[int, msgspec.Meta(ge=0)]
    action: Action


#: the actuators of protocol/services.py's table (a new actuator is added there and here)
Actuator = Literal["motion", "voice"]


class ActuatorDone(Message, frozen=True, tag="done"):
    """motion or voice -> learner: the action of step N has been performed (``ok`` false: it failed)."""

    robot: RobotId
    step: StepNumber
    service: Actuator
    ok: bool = True
    error: str = ""


class SenseRequest(Message, frozen=True, tag="sense"):
    """learner -> audio, range or vision: take the reading of step N; answer within ``timeout`` s."""

    robot: RobotId
    step: StepNumber
    sensor: Sensor
    timeout: Seconds


class TalkReading(Message, frozen=True, tag="talk"):
    """audio -> learner: how long the person talked; ``None``: no reading by the deadline."""

    robot: RobotId
    step: StepNumber
    seconds: Seconds | None = None


class DistanceReading(Message, frozen=True, tag="distance"):
    """range -> learner: distance to the person in cm; ``None``: no echo by the deadline."""

    robot: RobotId
    step: StepNumber
    cm: Centimetres | None = None


class EmotionReading(Message, frozen=True, tag="emotion"):
    """vision -> learner: the facial emotion; ``None``: no frame analysed by the deadline."""

    robot: RobotId
    step: StepNumber
    emotion: Emotion | None = None


class ParticipantResponse(Message, frozen=True, tag="response"):
    """participant -> the simulated sensor back-ends: how the simulated person responded in step N."""

    robot: RobotId
    step: StepNumber
    action: str
    talk_seconds: Seconds
    distance_cm: Centimetres
    emotion: Emotion
    engagement: Annotated[float, msgspec.Meta(ge=0, le=1)]


class ServiceStatus(Message, frozen=True, tag="status"):
    """Any service, as the reply to a query on ``<service>/status``: what it has received and dropped."""

    robot: RobotId
    step: StepNumber  # the last step the service handled
    service: str
    received: dict[str, int] = {}
    dropped: dict[str, int] = {}
    stale: int = 0
    failed: int = 0  # actions an actuator could not or would not perform (a device error, a pose beyond its limits)
    # the learner's: its algorithm, the steps of this run marked degraded, and how often a service it
    # watches came back after its liveliness token had gone (a restart, or a link back)
    algorithm: str = ""
    degraded: int = 0
    restarts: int = 0
    #: a sensor service's: its back-end, as its log names it (device, detector, models with their hashes)
    backend: str = ""


class ArmsPose(Message, frozen=True, tag="pose"):
    """motion -> monitors and tests: where the arms are, read back from the servos (degrees raised).

    Published when the arms settle (after an action, after going to rest for safety, when the service
    stops) and the answer to a get on ``motion/pose``. ``None``: that servo is not driven.
    """

    robot: RobotId
    step: StepNumber  # the last step the service performed
    left: float | None
    right: float | None
    at_rest: bool
    reason: str = ""  # why it reports: "done", "learner lost", "idle", "stopping", "query", "operator rest"


ControlKind = Literal["pause", "resume", "stop", "rest", "marker"]
CONTROL_KINDS: tuple[str, ...] = ("pause", "resume", "stop", "rest", "marker")
#: the longest marker note an operator may attach
MAX_NOTE = 1000


class ControlCommand(Message, frozen=True, tag="control"):
    """An operator (the browser console, Foxglove, ``manami inject``) -> learner and motion.

    ``pause``: present no new action (the step under way completes); ``resume``; ``stop``: end the
    session cleanly, everything saved; ``rest``: the arms go to rest now; ``marker``: ``note`` lands in
    the step log and the record, stamped with ``time``. ``step``: the step the operator last saw.
    """

    robot: RobotId
    command: ControlKind
    step: StepNumber = 0
    note: Annotated[str, msgspec.Meta(max_length=MAX_NOTE)] = ""
    time: Annotated[float, msgspec.Meta(ge=0)] = 0.0
    source: Annotated[str, msgspec.Meta(max_length=64)] = ""  # "console", "foxglove", "inject"


class LearnerTables(Message, frozen=True, tag="tables"):
    """learner -> the console (web) and monitors: what the learner holds after its step ``step``.

    Put on ``learner/tables`` after every step, and the answer to a get on it (a console opened at any
    step, or after the learner resumed from its checkpoint: it never has to replay the session).
    ``columns`` names the algorithm's columns: the categories, or the actions for those that choose
    among all actions (Q-learning, random). ``q``: the Q-table, a row a state (FRAC and Q; empty for the
    others); ``r``: each category's R-value R(c, tau_c) (FRAC and Q; empty for the others); ``values``:
    what the algorithm ranks in its state ``state`` now, one a column (FRAC: Q - R; a bandit: its
    index, ``None`` where it is infinite: a category never tried).
    """

    robot: RobotId
    algorithm: Annotated[str, msgspec.Meta(max_length=64)]
    step: StepNumber
    state: Annotated[int, msgspec.Meta(ge=0)]
    columns: tuple[str, ...]
    q: tuple[tuple[float, ...], ...] = ()
    r: tuple[float, ...] = ()
    values: tuple[float | None, ...] = ()


# --- the browser body (services/web) -------------------------------------------------------------
# The avatar page's camera, microphone and done reports come onto the bus through the web service;
# the browser back-ends of audio, range, vision, motion and voice read them and send the page cues.

#: the largest JPEG a camera frame may carry: the whole message must stay under codec.MAX_PAYLOAD
MAX_JPEG = 60 * 1024
PagePart = Literal["motion", "voice"]
#: the most poses one motion cue may carry (the longest choreography has 15)
MAX_POSES = 64


class CameraFrame(Message, frozen=True, tag="frame"):
    """web -> vision, range (browser back-ends): one downscaled JPEG from the avatar page's camera."""

    sensitivity: ClassVar[Sensitivity] = Sensitivity.RAW_MEDIA
    robot: RobotId
    jpeg: Annotated[bytes, msgspec.Meta(max_length=MAX_JPEG)]
    seq: Annotated[int, msgspec.Meta(ge=0)] = 0
    taken: Annotated[float, msgspec.Meta(ge=0)] = 0.0  # the page's wall clock when it left the page (s)


class MicLevel(Message, frozen=True, tag="level"):
    """The avatar page's microphone level (RMS over the last ``seconds``, 0..1), as pages sent it before
    they sent their sound (``MicAudio``): no longer on the bus, kept so that older recordings decode."""

    robot: RobotId
    rms: Annotated[float, msgspec.Meta(ge=0, le=1)]
    seconds: Annotated[float, msgspec.Meta(gt=0, le=1)] = 0.1
    taken: Annotated[float, msgspec.Meta(ge=0)] = 0.0


#: the avatar page's sound: 16 kHz mono, 16-bit little-endian PCM (what Silero VAD hears)
MIC_RATE = 16000
#: the most sound one MicAudio may carry: 0.5 s (the page sends 0.1 s chunks)
MAX_PCM = MIC_RATE


class MicAudio(Message, frozen=True, tag="audio"):
    """web -> audio (browser back-end): a chunk of the avatar page's microphone, ``MIC_RATE`` Hz mono
    16-bit little-endian PCM. ``start``: its first sample's index in the page's stream (0 when the page
    opens the microphone: a new stream begins); ``taken``: the page's wall clock when it left (s)."""

    sensitivity: ClassVar[Sensitivity] = Sensitivity.RAW_MEDIA
    robot: RobotId
    pcm: Annotated[bytes, msgspec.Meta(max_length=MAX_PCM)] = b""
    start: Annotated[int, msgspec.Meta(ge=0)] = 0
    taken: Annotated[float, msgspec.Meta(ge=0)] = 0.0


class AvatarCue(Message, frozen=True, tag="cue"):
    """motion or voice (browser back-ends) -> web -> the avatar page: perform this now.

    motion: ``poses`` as (left, right, beats) degrees raised, ``beat_seconds`` the tempo; voice:
    ``words`` and the ``voice`` file's name under the web service's ``/voices/`` (``""``: none, the
    page speaks the words itself), of the catalogue's ``action``. ``cue`` numbers the cues of one back-end; the page's done report
    names it.
    """

    robot: RobotId
    cue: Annotated[int, msgspec.Meta(ge=0)]
    part: PagePart
    poses: Annotated[tuple[tuple[float, float, float], ...], msgspec.Meta(max_length=MAX_POSES)] = ()
    beat_seconds: Annotated[float, msgspec.Meta(ge=0, le=10)] = 0.0
    words: Annotated[str, msgspec.Meta(max_length=MAX_NOTE)] = ""
    voice: Annotated[str, msgspec.Meta(max_length=128)] = ""
    #: voice: the catalogue action whose words these are (the web service sends the page its own
    #: catalogue's words for it, and nothing for an id it does not know)
    action: Annotated[str, msgspec.Meta(max_length=64)] = ""


class AvatarDone(Message, frozen=True, tag="avatar_done"):
    """The avatar page -> web -> motion or voice (browser back-ends): cue ``cue`` has been performed."""

    robot: RobotId
    cue: Annotated[int, msgspec.Meta(ge=0)]
    part: PagePart
    ok: bool = True
    error: Annotated[str, msgspec.Meta(max_length=MAX_NOTE)] = ""


Reading = TalkReading | DistanceReading | EmotionReading
BusMessage = (
    ActionCommand
    | ActuatorDone
    | SenseRequest
    | TalkReading
    | DistanceReading
    | EmotionReading
    | ParticipantResponse
    | ServiceStatus
    | StepRecord
    | LearnerTables
    | ArmsPose
    | ControlCommand
    | CameraFrame
    | MicLevel
    | AvatarCue
    | AvatarDone
    | MicAudio
)

#: the message types tagged raw media (a person's face or voice), derived from their tags
RAW_MEDIA_TYPES: frozenset[type[Message]] = frozenset(
    kind for kind in get_args(BusMessage) if kind.sensitivity is Sensitivity.RAW_MEDIA
)


def is_raw_media(message: Message) -> bool:
    """Whether ``message`` carries raw media (its type's ``sensitivity`` tag)."""
    return type(message).sensitivity is Sensitivity.RAW_MEDIA
