"""The web service's decisions, with no bus and no server: who may open a socket, what a page may
send, and what the console shows.

``socket_refusal`` decides a socket's handshake: its Origin must be a page of this server's own
address (``origin_refusal``, ``ServedAt``), its token the page's own, and fewer than its kind's
``SocketLimits.most_open`` already open. ``MessageGuard`` bounds each open socket's messages (size,
a ``TokenBucket`` of messages a second; far over the rate, the socket is closed).

``CueGate`` lets through to the page only cues of the robot's own catalogue (a voice cue is sent
that catalogue's words, a motion cue must be an arm motion's choreography).

``PageGate`` turns one WebSocket message from the avatar page into a bus message, or refuses it
with a reason (too big, not JSON, not a known kind, out of range, too much sound): the page may send
only its own media and done reports. A binary message is media, after 8 bytes of the page's clock
(float64 little-endian, ms since the epoch): a JPEG (a camera frame), or ``PCM1``, the index of its
first sample in the page's stream (uint64 little-endian) and 16 kHz mono 16-bit PCM (the
microphone, at most ``MAX_PCM`` bytes a message). The sound may come at ``AUDIO_RATE`` samples a
second at most, in bursts of up to ``AUDIO_BURST`` samples (a ``TokenBucket``); what comes over is
dropped and counted, never queued. A text message is JSON: ``{"type": "done", "cue", "part", "ok",
"error"}``.

``ConsoleView`` follows the session from the bus (step records, the learner's tables, action
commands, liveliness, controls) and gives the console its state as one JSON-able dict. It shows
the tables the learner puts on ``learner/tables`` (or answers a get with), never learning itself.
"""

from __future__ import annotations

import hmac
import ipaddress
import math
import secrets
import struct
import time
import urllib.parse
from collections.abc import Callable, Iterable
from typing import Any, Literal

import msgspec

from protocol import keys
from protocol.catalogue import Catalogue, Motion
from protocol.codec import MAX_PAYLOAD, BadPayload, decode_checked, decode_json, encode
from protocol.messages import (
    MAX_JPEG,
    MAX_NOTE,
    MAX_PCM,
    MIC_RATE,
    ActionCommand,
    AvatarCue,
    AvatarDone,
    CameraFrame,
    ControlCommand,
    LearnerTables,
    MicAudio,
    StepRecord,
)
from services.common.personal_data import marker_warning
from protocol.catalogue import voice_file
from protocol.choreography import REST_ANGLE, choreography

FRAME_HEADER = struct.Struct("<d")
JPEG_START = b"\xff\xd8"
#: a sound message's header: the page's clock (ms), ``PCM1``, its first sample's index in the stream
AUDIO_HEADER = struct.Struct("<d4sQ")
PCM_MAGIC = b"PCM1"
#: the page's sound: 16000 samples a second and 10% for a fast clock, in bursts of up to 1 s (a
#: network stall delivers the chunks the page queued meanwhile at once)
AUDIO_RATE = MIC_RATE * 1.1
AUDIO_BURST = MIC_RATE
#: steps of talk and reward the console's plot keeps
HISTORY = 600


def parse_listen(listen: str) -> tuple[str, int]:
    """``web.listen`` (``HOST:PORT``) as a host and a port."""
    host, sep, port = listen.rpartition(":")
    if not sep or not port.isdigit() or not host:
        raise ValueError(f"web.listen: expected HOST:PORT, not {listen!r}")
    return host.strip("[]"), int(port)


def new_token() -> str:
    return secrets.token_hex(16)


def token_ok(given: str | None, expected: str) -> bool:
    return bool(given) and hmac.compare_digest(str(given).encode(), expected.encode())


#: the host names a browser may use for a page served on loopback (browsers resolve ``localhost``
#: to loopback themselves, so no other site's page can carry it: DNS rebinding needs a name of its own)
LOCALHOST = "localhost"
WILDCARD_HOSTS = ("0.0.0.0", "::", "")
DEFAULT_PORTS = {"http": 80, "https": 443}


class ServedAt(msgspec.Struct, frozen=True):
    """Where the pages are served: ``web.listen``'s host and port, ``web.origins``, the machine's names."""

    host: str
    port: int
    origins: tuple[str, ...] = ()  # other addresses the pages are opened at (a TLS proxy's)
    names: tuple[str, ...] = ()  # the machine's own names (its hostname), for a wildcard listen


def _origin_parts(text: str) -> tuple[str, str, int] | None:
    """``scheme://host[:port]`` as (scheme, host, port), the port its scheme's default if not given."""
    try:
        parts = urllib.parse.urlsplit(text)
        port = parts.port
    except ValueError:
        return None
    if parts.scheme not in DEFAULT_PORTS or not parts.hostname or parts.path or parts.query or parts.username:
        return None
    return parts.scheme, parts.hostname.lower(), port or DEFAULT_PORTS[parts.scheme]


def _is_ip(host: str) -> bool:
    try:
        ipaddress.ip_address(host)
    except ValueError:
        return False
    return True


def _loopback(host: str) -> bool:
    return host == LOCALHOST or (_is_ip(host) and ipaddress.ip_address(host).is_loopback)


def origin_refusal(origin: str | None, scheme: str, host_header: str | None, served: ServedAt) -> str | None:
    """Why a socket whose handshake came with ``origin`` is refused, or None: it is a page of this
    server's own address. ``scheme`` is the socket's as served (``ws``: the page is ``http``, ``wss``:
    ``https``), ``host_header`` the handshake's Host.

    The Origin must be ``scheme://host:port`` with this server's port and its listen host (a
    loopback listen: any loopback address or ``localhost``); listening on every interface, the host
    the browser asked for (the Host header), which must be an IP address, ``localhost`` or one of the
    machine's names (any other name may be a stranger's, re-pointed at this machine). ``web.origins``
    adds addresses as they are (a proxy's). No Origin: None (a browser always sends one; a program
    can forge any, so the token alone stands between it and the socket)."""
    if origin is None:
        return None
    shown = repr(origin[:100])
    given = _origin_parts(origin)
    if given is None:
        return f"Origin {shown} is not a page's address"
    if any(_origin_parts(extra) == given for extra in served.origins):
        return None
    page_scheme = "https" if scheme == "wss" else "http"
    host = served.host.lower()
    wildcard = host in WILDCARD_HOSTS
    if wildcard:
        asked = _origin_parts(f"{page_scheme}://{host_header}") if host_header else None
        names = {LOCALHOST, *(n.lower() for n in served.names)}
        allowed = asked is not None and asked[1:] == given[1:] and (_is_ip(given[1]) or given[1] in names)
    else:
        allowed = given[1] == host or (_loopback(host) and _loopback(given[1]))
    if given[0] != page_scheme or given[2] != served.port or not allowed:
        where = f"{page_scheme}://{'<this machine>' if wildcard else served.host}:{served.port}"
        return f"Origin {shown} is not this server's ({where}): a page of another site"
    return None


class SocketLimits(msgspec.Struct, frozen=True):
    """One kind of socket's bounds: how many may be open at once, the largest message, and the
    messages a second (``rate``, in bursts of ``burst``)."""

    kind: str
    most_open: int
    max_message: int
    rate: float
    burst: float


#: the avatar page sends at most 30 frames a second (web.fps), 10 sound chunks and a few done reports;
#: a burst of 2 s is what a stalled link delivers at once (the page stops queueing at 256 KiB unsent)
AVATAR_LIMITS = SocketLimits("avatar", most_open=4, max_message=MAX_PAYLOAD, rate=60, burst=120)
#: a console sends a button's press: a note of MAX_NOTE characters, each escaped in JSON (6 bytes), and the rest
CONSOLE_LIMITS = SocketLimits("console", most_open=8, max_message=6 * MAX_NOTE + 1024, rate=5, burst=20)


class SocketOverrun(BadPayload):
    """A socket far over its rate: it is closed."""


class MessageGuard:
    """One open socket's message bounds. A message over the rate (``limits.rate`` a second, bursts of
    ``limits.burst``) or over ``limits.max_message`` is refused (dropped and counted); a socket that
    goes on at over twice its rate, until its drops outrun the rate by another burst, is closed (the
    drops come out of a second bucket of the same rate and burst)."""

    def __init__(self, limits: SocketLimits, clock: Callable[[], float] = time.monotonic) -> None:
        self.limits = limits
        self.messages = TokenBucket(limits.rate, limits.burst, clock)
        self.slack = TokenBucket(limits.rate, limits.burst, clock)

    def admit(self, size: int) -> None:
        """Raises ``BadPayload`` for a message to drop, ``SocketOverrun`` for a socket to close."""
        limits = self.limits
        if not self.messages.take():
            if not self.slack.take():
                raise SocketOverrun(f"over twice the {limits.kind} socket's {limits.rate:g} messages a second")
            raise BadPayload(f"over the {limits.kind} socket's {limits.rate:g} messages a second: dropped")
        if size > limits.max_message:
            raise BadPayload(
                f"a message of {size} bytes is over the {limits.kind} socket's {limits.max_message}-byte limit"
            )


def socket_refusal(
    limits: SocketLimits,
    token: str | None,
    expected: str,
    origin: str | None,
    scheme: str,
    host_header: str | None,
    served: ServedAt,
    open_now: int,
) -> tuple[int, str] | None:
    """Whether a socket's handshake is refused: the HTTP status and the reason (naming no token), or
    None. First its Origin, then its token, then the count of this kind already open."""
    refused = origin_refusal(origin, scheme, host_header, served)
    if refused is not None:
        return 403, refused
    if not token_ok(token, expected):
        return 403, f"the {limits.kind} socket needs its token: a wrong or missing one"
    if open_now >= limits.most_open:
        return 503, f"{open_now} {limits.kind} sockets are open already, {limits.most_open} at most"
    return None


class DoneFromPage(msgspec.Struct, frozen=True, tag="done", forbid_unknown_fields=True):
    cue: int
    part: Literal["motion", "voice"]
    ok: bool = True
    error: str = ""


class TokenBucket:
    """``rate`` a second, at most ``burst`` at once (it starts full): the page's sound samples, a
    socket's messages."""

    def __init__(self, rate: float, burst: float, clock: Callable[[], float] = time.monotonic) -> None:
        self.rate, self.burst, self.clock = rate, burst, clock
        self.left = burst
        self._at = clock()

    def take(self, amount: float = 1) -> bool:
        """Whether ``amount`` more fit (then it is taken from the bucket)."""
        now = self.clock()
        self.left = min(self.burst, self.left + (now - self._at) * self.rate)
        self._at = now
        if amount > self.left:
            return False
        self.left -= amount
        return True


class ControlFromConsole(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    command: str
    note: str = ""
    step: int = 0


class PageGate:
    """Checks what one avatar page sends; ``refused`` counts what it dropped, by reason."""

    def __init__(
        self, robot: str, limit: int = MAX_PAYLOAD, camera: bool = True, budget: TokenBucket | None = None
    ) -> None:
        self.robot = robot
        self.limit = limit
        self.camera = camera  # false: no camera consent, a frame is refused whatever the page does
        self.seq = 0
        self.budget = budget or TokenBucket(AUDIO_RATE, AUDIO_BURST)

    def admit(self, data: bytes | str) -> CameraFrame | MicAudio | AvatarDone:
        """The bus message for one WebSocket message; ``BadPayload`` names why it is refused."""
        size = len(data)
        if size > self.limit:
            raise BadPayload(f"a message of {size} bytes is over the {self.limit}-byte limit")
        if isinstance(data, bytes):
            if data[FRAME_HEADER.size : FRAME_HEADER.size + len(PCM_MAGIC)] == PCM_MAGIC:
                return self._sound(data)
            if not self.camera:
                raise BadPayload("a camera frame, and the camera is off (web.camera: no consent to the camera)")
            return self._frame(data)
        try:
            item = decode_json(data, DoneFromPage)
        except msgspec.DecodeError as exc:
            raise BadPayload(f"not a done report: {exc}") from None
        done: AvatarDone = self._checked(
            AvatarDone(robot=self.robot, cue=item.cue, part=item.part, ok=item.ok, error=item.error[:500])
        )
        return done

    @staticmethod
    def _taken(taken_ms: float, what: str) -> float:
        if not math.isfinite(taken_ms) or taken_ms < 0:
            raise BadPayload(f"the {what}'s clock stamp {taken_ms!r} is not a time")
        return taken_ms / 1000

    def _sound(self, data: bytes) -> MicAudio:
        if len(data) < AUDIO_HEADER.size:
            raise BadPayload("a sound message is cut short in its header")
        taken_ms, _, start = AUDIO_HEADER.unpack_from(data)
        pcm = data[AUDIO_HEADER.size :]
        if len(pcm) > MAX_PCM or len(pcm) % 2:
            raise BadPayload(f"sound of {len(pcm)} bytes: 16-bit samples, at most {MAX_PCM} bytes a message")
        taken = self._taken(taken_ms, "sound")
        if not self.budget.take(len(pcm) // 2):
            raise BadPayload(
                f"sound over the page's budget ({self.budget.rate:.0f} samples a second, bursts of"
                f" {self.budget.burst:.0f}): {len(pcm) // 2} samples dropped"
            )
        checked: MicAudio = self._checked(MicAudio(robot=self.robot, pcm=pcm, start=start, taken=taken))
        return checked

    def _frame(self, data: bytes) -> CameraFrame:
        if len(data) <= FRAME_HEADER.size or data[FRAME_HEADER.size : FRAME_HEADER.size + 2] != JPEG_START:
            raise BadPayload("a binary message must be a clock stamp and a JPEG or sound")
        (taken_ms,) = FRAME_HEADER.unpack_from(data)
        jpeg = data[FRAME_HEADER.size :]
        if len(jpeg) > MAX_JPEG:
            raise BadPayload(f"a JPEG of {len(jpeg)} bytes is over the {MAX_JPEG}-byte limit")
        self._taken(taken_ms, "frame")
        self.seq += 1
        checked: CameraFrame = self._checked(
            CameraFrame(robot=self.robot, jpeg=jpeg, seq=self.seq, taken=taken_ms / 1000)
        )
        return checked

    @staticmethod
    def _checked(message: Any) -> Any:
        # the bus's own check (ranges, NaN), so what passes here passes every receiver
        return decode_checked(encode(message), type(message))


class CueGate:
    """What of the bus's cues reaches the avatar page: only what the robot's own catalogue holds.

    A voice cue names its catalogue action; the page is sent that action's words from the web
    service's catalogue (never the cue's) and its voice file (``<id>.wav``) or none. A motion cue's
    poses must be one of the arm motions' own choreography, or the rest pose. Anything else is
    refused with ``BadPayload`` (the service drops and counts it on the cue's key)."""

    def __init__(self, catalogue: Catalogue) -> None:
        self.catalogue = catalogue
        rest = ((REST_ANGLE, REST_ANGLE, 0.0),)  # services/motion/backends/browser.py's ``rest``
        self.motions = {tuple((p.left, p.right, p.beats) for p in choreography(m)) for m in Motion} | {rest}

    def admit(self, cue: AvatarCue) -> AvatarCue:
        if cue.part == "motion":
            if cue.poses not in self.motions:
                raise BadPayload(f"motion cue {cue.cue}: its poses are no arm motion's; refused")
            return cue
        index = self.catalogue.index_of.get(cue.action)
        if index is None:
            raise BadPayload(f"voice cue {cue.cue}: action {cue.action!r} is not in the catalogue; refused")
        own = self.catalogue.actions[index]
        voice = cue.voice if cue.voice == voice_file("", own).name else ""
        return msgspec.structs.replace(cue, words=own.words, voice=voice)


def control_from_console(data: str, robot: str, step: int) -> ControlCommand:
    """A console's button press as the ControlCommand the learner and motion obey."""
    try:
        item = decode_json(data, ControlFromConsole)
    except msgspec.DecodeError as exc:
        raise BadPayload(f"not a control: {exc}") from None
    try:
        return msgspec.convert(
            {
                "robot": robot,
                "command": item.command,
                "note": item.note,
                "step": max(0, item.step) or step,
                "time": time.time(),
                "source": "console",
                "type": "control",
            },
            ControlCommand,
        )
    except msgspec.ValidationError as exc:
        raise BadPayload(f"not a control: {exc}") from None


class ConsoleView:
    """What the console shows, kept current from the bus."""

    def __init__(
        self,
        catalogue: Catalogue,
        services: Iterable[str] = (*keys.SENSOR_SERVICES, *keys.ACTUATOR_SERVICES, "learner", keys.AVATAR),
    ):
        self.catalogue = catalogue
        self.tables: LearnerTables | None = None
        self.tables_heard = 0  # the tables put on the bus so far (a get's late answer must not undo them)
        self.started = time.time()
        self.services = tuple(services)
        self.alive: set[str] = set()
        self.last: StepRecord | None = None
        self.presenting: ActionCommand | None = None
        self.history: list[tuple[int, float | None, float]] = []
        self.paused = False
        self.stopped = False
        self.markers: list[dict[str, Any]] = []
        self.version = 0  # grows with every change: a console's sender sends only new versions

    def on_tables(self, tables: LearnerTables, heard_before: int | None = None) -> None:
        """The learner's tables: put after a step (``heard_before`` None), or a get's answer, asked when
        ``heard_before`` tables had been heard (dropped if more were heard meanwhile: they are newer)."""
        if heard_before is None:
            self.tables_heard += 1
        elif heard_before != self.tables_heard:
            return
        self.tables = tables
        self.version += 1

    def on_record(self, record: StepRecord) -> None:
        self.last = record
        self.history = (self.history + [(record.step, record.talk_seconds, record.reward)])[-HISTORY:]
        self.markers += [
            {"time": m.time, "note": m.note, "step": record.step, "warning": marker_warning(m.note) or ""}
            for m in record.markers
        ]
        self.version += 1

    def on_action(self, command: ActionCommand) -> None:
        self.presenting = command
        self.version += 1

    def on_alive(self, service: str, up: bool) -> None:
        (self.alive.add if up else self.alive.discard)(service)
        self.version += 1

    def on_control(self, command: ControlCommand) -> None:
        if command.command == "pause":
            self.paused = True
        elif command.command == "resume":
            self.paused = False
        elif command.command == "stop":
            self.stopped = True
        self.version += 1

    def _tables(self) -> dict[str, Any]:
        tables = self.tables
        if tables is None:
            return {"q": [], "columns": [], "r": [], "values": [], "learned": None}
        return {
            "q": [[round(v, 3) for v in row] for row in tables.q],
            "columns": list(tables.columns),
            "r": [round(v, 3) for v in tables.r],
            "values": [None if v is None else round(v, 3) for v in tables.values],
            "learned": {"algorithm": tables.algorithm, "step": tables.step, "state": tables.state},
        }

    def _presenting(self, command: ActionCommand) -> dict[str, Any]:
        """What the robot performs for ``command``: its catalogue's words (the actuators say those)."""
        index = self.catalogue.index_of.get(command.action.id)
        own = None if index is None else self.catalogue.actions[index]
        return {
            "step": command.step,
            "action": command.action.id,
            "category": command.action.category if own is None else own.category,
            "words": "(not in the catalogue: refused by the robot)" if own is None else own.words,
        }

    def snapshot(self) -> dict[str, Any]:
        record = self.last
        step: dict[str, Any] | None = None
        if record is not None:
            step = {
                "step": record.step,
                "state": record.state,
                "next_state": record.next_state,
                "category": self.catalogue.categories[record.category],
                "action": record.action,
                "talk": record.talk_seconds,
                "distance": record.distance_cm,
                "emotion": None if record.emotion is None else str(record.emotion),
                "degraded": list(record.degraded_sensors),
                "not_done": list(record.missing_actuators),
                "not_sensed": list(record.not_sensed or ()),  # no consent: shown as such, not as a miss
                "score": record.score,
                "reward": record.reward,
                "forgot": record.forgot,
                "time": record.time,
            }
        presenting = self.presenting
        return {
            "version": self.version,
            "started": self.started,
            "now": time.time(),
            "step": step,
            "presenting": None if presenting is None else self._presenting(presenting),
            **self._tables(),
            "categories": list(self.catalogue.categories),
            "history": [{"step": s, "talk": t, "reward": r} for s, t, r in self.history],
            "alive": {service: service in self.alive for service in self.services},
            "paused": self.paused,
            "stopped": self.stopped,
            "markers": self.markers[-20:],
        }
