"""Every process on a robot's bus, in one table: what it is, the module that runs it, and its dataflow.

A row (``ServiceSpec``) says which keys a service puts on, subscribes to, answers gets on, asks,
which liveliness tokens it holds and whose it watches, each key relative to the robot's prefix
``manami/<robot>/`` (``protocol/keys.py`` puts the prefix on) with the message type it carries.
The robot's services are ``SERVICES``; the tools that join the bus from a terminal (``manami
foxglove``, ``inject``, ``echo``, ...) are ``TOOLS``.

Derived from here: the launch order of ``manami up`` (``launch_order``), ``manami run``'s choices,
the config's service names, the keys (``protocol/keys.py``), the learner's subscriptions and
publishers, the hostile fault scenario's targets (``services/faults/hostile.py``), the router's
access control and the identities ``manami certs`` makes, one per service (``services/certs/acl.py``:
each may send its row's ``rights`` and is delivered its ``deliveries``), and the graph of
docs/dataflow.md (``manami dataflow``). tests/protocol/test_dataflow.py checks that every key heard
has a publisher, that a real session uses exactly the keys of the table, and that the ACL grants
each identity its row and no more. The
sensor services' and the learner's rows are made from the sensor table (``protocol/sensors.py``): a
sensor added there is published, requested and heard without a change here; what web and the learner
hear of the actuators, from the actuators' rows.

A row is what the process does with its default back-end and, marked ``browser``, what it does
only with the browser body (``manami up --body browser``: the avatar page is the robot's camera,
microphone, arms and voice). A fleet process (config ``robots``) uses the same keys for each robot
it serves, or fewer (a fleet's actuators keep no safe state: no controls, no pose).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import Literal

from protocol.messages import (
    RAW_MEDIA_TYPES,
    ActionCommand,
    ActuatorDone,
    ArmsPose,
    AvatarCue,
    AvatarDone,
    CameraFrame,
    ControlCommand,
    LearnerTables,
    Message,
    MicAudio,
    ParticipantResponse,
    SenseRequest,
    ServiceStatus,
    StepRecord,
)
from protocol.sensors import SENSORS, SensorTable

Kind = Literal["router", "sensor", "actuator", "participant", "web", "learner", "tool"]
#: whose certificate a process shows on a TLS bus: the robot's, the PC's (``learner``; the operator's
#: tools run there too), or none of its own (``""``: the router)
Identity = Literal["robot", "learner", ""]

# --- the keys, relative to manami/<robot>/ ---------------------------------------------------------
# Scheme: ``<publisher>/<topic...>``: the first segment names the service that owns the key (access
# control goes by it); ``control/`` is the operator's, ``avatar/`` the web service's token for the page.
ACTION = "learner/action"
STEP = "learner/step"
#: the learner's tables after its last step (``LearnerTables``), put after each step and answered to a get
TABLES = "learner/tables"
CONTROL = "control/command"
RESPONSE = "participant/response"
POSE = "motion/pose"
#: the liveliness token the web service holds while an avatar page is connected (``avatar/alive``)
AVATAR = "avatar"
#: every key of a robot (the subscription of the tools that watch it all)
EVERYTHING = "**"
#: every service's liveliness token (``<service>/alive``)
ANY_ALIVE = "*/alive"
#: every service's status queryable
ANY_STATUS = "*/status"


def sense_key(sensor: str) -> str:
    """Where the learner asks a sensor for the reading of a step: ``learner/sense/<sensor>``."""
    return f"learner/sense/{sensor}"


def reading_key(sensor: str, service: str) -> str:
    """Where a sensor's service puts its readings: ``<service>/<sensor>`` (``audio/talk``)."""
    return f"{service}/{sensor}"


def done_key(actuator: str) -> str:
    return f"{actuator}/done"


def cue_key(service: str) -> str:
    """Where motion's or voice's browser back-end puts the avatar page's cues."""
    return f"{service}/cue"


def web_key(topic: str) -> str:
    """What the web service puts from the avatar page: ``web/frame``, ``web/audio``, ``web/done``."""
    return f"web/{topic}"


def alive_key(service: str) -> str:
    return f"{service}/alive"


def status_key(service: str) -> str:
    return f"{service}/status"


def matches(pattern: str, key: str) -> bool:
    """Whether the key expression ``pattern`` (``*``: one segment, ``**``: any number) covers ``key``."""
    return _matches(pattern.split("/"), key.split("/"))


def _matches(pattern: list[str], key: list[str]) -> bool:
    if not pattern:
        return not key
    if pattern[0] == "**":
        return any(_matches(pattern[1:], key[i:]) for i in range(len(key) + 1))
    return bool(key) and pattern[0] in ("*", key[0]) and _matches(pattern[1:], key[1:])


# --- the table ------------------------------------------------------------------------------------
Part = Literal["publishes", "subscribes", "answers", "asks", "tokens", "watches"]
PARTS: tuple[Part, ...] = ("publishes", "subscribes", "answers", "asks", "tokens", "watches")
#: the messages of Zenoh's access control each part of a row sends (``access_control.rules[].messages``);
#: a liveliness subscriber with history (``AliveServices``) also sends a liveliness query
ACL_MESSAGES: dict[Part, tuple[str, ...]] = {
    "publishes": ("put",),
    "subscribes": ("declare_subscriber",),
    "answers": ("declare_queryable", "reply"),
    "asks": ("query",),
    "tokens": ("liveliness_token",),
    "watches": ("declare_liveliness_subscriber", "liveliness_query"),
}


#: what the router delivers to a process for each part of its row (``flows: ["egress"]``): the messages
#: it subscribed to, the gets on its queryables, the replies to its gets, the tokens it watches
DELIVERED: dict[Part, tuple[str, ...]] = {
    "subscribes": ("put",),
    "answers": ("query",),
    "asks": ("reply",),
    "watches": ("liveliness_token",),
}
#: what only a process that names its key hears: never delivered on a wildcard subscription (a tool's
#: ``**``), so a child's camera frames reach only the services whose row subscribes to them
RAW_MEDIA: tuple[type[Message], ...] = tuple(sorted(RAW_MEDIA_TYPES, key=lambda kind: kind.__name__))


@dataclass(frozen=True)
class Flow:
    """One key a process uses, relative to ``manami/<robot>/``, and the message type on it.

    ``message``: ``None`` for a liveliness token (no payload), or for a tool that puts whatever its
    user names. ``browser``: used only with the browser body. ``note``: for a key put that no
    service subscribes to, who hears it; else why the process uses the key.
    """

    key: str
    message: type[Message] | None = None
    browser: bool = False
    note: str = ""

    @property
    def wildcard(self) -> bool:
        return "*" in self.key


@dataclass(frozen=True)
class ServiceSpec:
    """``name``: the service, its config section and its key segment. ``module``: ``python -m`` runs it.
    ``identity``: the TLS identity whose certificate it shows (``""``: the router, which has none of its own).

    ``publishes``: keys it puts on; ``subscribes``: keys it hears; ``answers``: its queryables (a get
    on the key is answered with the message); ``asks``: gets it sends; ``tokens``: the liveliness
    tokens it holds; ``watches``: the liveliness tokens it follows (a subscriber, or a get);
    ``awaits_listeners``: it waits for the tokens of the services that hear what it puts before it
    begins (so it starts after them). ``summary``: what it does, in a few words (docs/dataflow.md).
    """

    name: str
    kind: Kind
    module: str
    identity: Identity = "robot"
    publishes: tuple[Flow, ...] = ()
    subscribes: tuple[Flow, ...] = ()
    answers: tuple[Flow, ...] = ()
    asks: tuple[Flow, ...] = ()
    tokens: tuple[Flow, ...] = ()
    watches: tuple[Flow, ...] = ()
    awaits_listeners: bool = False
    summary: str = field(default="", compare=False)

    def flows(self) -> Iterator[tuple[Part, Flow]]:
        """Every flow of the row with its part (``publishes``, ``subscribes``, ...), in that order."""
        for part in PARTS:
            for flow in getattr(self, part):
                yield part, flow

    def deliveries(self, services: Iterable[ServiceSpec]) -> dict[str, tuple[str, ...]]:
        """What the router must deliver to this process (``DELIVERED``), each message and its keys: a
        wildcard subscription gets the keys of ``services`` it covers that carry no ``RAW_MEDIA``; a
        queryable, the gets of ``services`` on a wildcard that covers it (``*/status``; not a tool's
        ``**``, which may ask for anything its user names)."""
        services = tuple(services)
        put = sorted({f.key for s in services for f in s.publishes if not f.wildcard and f.message not in RAW_MEDIA})
        asked = list(dict.fromkeys(f.key for s in services for f in s.asks if f.wildcard and f.key != EVERYTHING))
        out: dict[str, list[str]] = {}
        for part, flow in self.flows():
            if part not in DELIVERED:
                continue
            covered = [flow.key]
            if part == "subscribes" and flow.wildcard:
                covered = [k for k in put if matches(flow.key, k)]
            elif part == "answers":
                covered += [k for k in asked if matches(k, flow.key)]
            for message in DELIVERED[part]:
                keys = out.setdefault(message, [])
                keys += [k for k in covered if k not in keys]
        return {message: tuple(keys) for message, keys in out.items() if keys}

    def rights(self) -> dict[str, tuple[str, ...]]:
        """What the router's access control must let this process send, as Zenoh's ACL names the
        messages (``put``, ``declare_subscriber``, ...): each message and its keys, in table order
        (the browser body's included: a robot may run either body)."""
        out: dict[str, list[str]] = {}
        for part, flow in self.flows():
            for message in ACL_MESSAGES[part]:
                keys = out.setdefault(message, [])
                if flow.key not in keys:
                    keys.append(flow.key)
        return {message: tuple(keys) for message, keys in out.items()}


def _service(
    name: str,
    kind: Kind,
    summary: str,
    identity: Identity = "robot",
    publishes: Iterable[Flow] = (),
    subscribes: Iterable[Flow] = (),
    answers: Iterable[Flow] = (),
    asks: Iterable[Flow] = (),
    tokens: Iterable[Flow] = (),
    watches: Iterable[Flow] = (),
    awaits_listeners: bool = False,
) -> ServiceSpec:
    """A service of the bus: besides its own flows it holds ``<name>/alive`` (it is up and listening)
    and answers ``<name>/status`` (what it received and dropped), as every service node does."""
    return ServiceSpec(
        name,
        kind,
        f"services.{name}",
        identity,
        publishes=tuple(publishes),
        subscribes=tuple(subscribes),
        answers=(Flow(status_key(name), ServiceStatus), *answers),
        asks=tuple(asks),
        tokens=(Flow(alive_key(name)), *tokens),
        watches=tuple(watches),
        awaits_listeners=awaits_listeners,
        summary=summary,
    )


_WATCH_ALL = Flow(ANY_ALIVE)
#: what each sensor service's browser back-end hears of the avatar page
_BROWSER_INPUT: dict[str, Flow] = {
    "audio": Flow(web_key("audio"), MicAudio, browser=True, note="the page's microphone: its sound (raw media)"),
    "range": Flow(web_key("frame"), CameraFrame, browser=True, note="the page's camera: a face's size"),
    "vision": Flow(web_key("frame"), CameraFrame, browser=True, note="the page's camera: a face's emotion"),
}


def _sensor_service(name: str, summary: str, sensors: SensorTable) -> ServiceSpec:
    mine = [s for s in sensors if s.service == name]
    return _service(
        name,
        "sensor",
        summary,
        publishes=[Flow(reading_key(s.name, name), s.reading) for s in mine],
        subscribes=[
            *(Flow(sense_key(s.name), SenseRequest) for s in mine),
            Flow(RESPONSE, ParticipantResponse, note="the simulated back-end reports the simulated person"),
            *([_BROWSER_INPUT[name]] if name in _BROWSER_INPUT else []),
        ],
        asks=[Flow(RESPONSE, ParticipantResponse, note="a response it missed: participant/response?step=N")],
    )


def _actuator_service(
    name: str,
    summary: str,
    publishes: Iterable[Flow] = (),
    answers: Iterable[Flow] = (),
    browser_part: bool = False,
    control: str = "",
) -> ServiceSpec:
    """An actuator: an action command in, a done report out. ``browser_part``: the avatar page can be
    its body (a browser back-end, ``AvatarCue.part``); ``control``: what an operator's control makes it do."""
    return _service(
        name,
        "actuator",
        summary,
        publishes=[
            Flow(done_key(name), ActuatorDone),
            *publishes,
            *(
                [Flow(cue_key(name), AvatarCue, browser=True, note="the browser back-end's cues")]
                if browser_part
                else []
            ),
        ],
        subscribes=[
            Flow(ACTION, ActionCommand),
            Flow(CONTROL, ControlCommand, note=control),
            *(
                [Flow(web_key("done"), AvatarDone, browser=True, note="the page performed a cue")]
                if browser_part
                else []
            ),
        ],
        answers=answers,
        watches=[Flow(ANY_ALIVE, note="the learner's token going makes it safe")],
    )


def service_table(sensors: SensorTable = SENSORS) -> tuple[ServiceSpec, ...]:
    """The robot's services, the rows of the sensor services and of the learner made from ``sensors``,
    what web and the learner hear of the actuators from the actuators' rows.

    In launch order (``launch_order`` derives it, and checks it): the router first, the sensors,
    actuators, participant and web; the learner last (it waits for its listeners' tokens).
    """
    robot = (
        ServiceSpec("router", "router", "services.router", "", summary="the Zenoh router every process connects to"),
        _sensor_service("audio", "how long the person talks", sensors),
        _sensor_service("range", "how far away the person is", sensors),
        _sensor_service("vision", "the person's facial emotion", sensors),
        _actuator_service(
            "motion",
            "the arms perform the action's moves",
            publishes=[Flow(POSE, ArmsPose, note="for monitors (Foxglove, manami record) and tests")],
            answers=[Flow(POSE, ArmsPose, note="where the arms are now")],
            browser_part=True,
            control="rest and stop: the arms go to rest at once",
        ),
        _actuator_service("voice", "the robot says the action's words", browser_part=True),
        _service(
            "participant",
            "participant",
            "a simulated person answering each action (stands in for a child)",
            publishes=[Flow(RESPONSE, ParticipantResponse)],
            subscribes=[Flow(ACTION, ActionCommand)],
            answers=[Flow(RESPONSE, ParticipantResponse, note="a past step's response, for a sensor that missed it")],
        ),
    )
    actuators = [s for s in robot if s.kind == "actuator"]
    cues = [f for a in actuators for f in a.publishes if f.key == cue_key(a.name)]
    return (
        *robot,
        _service(
            "web",
            "web",
            "the avatar page (the browser body) and the experimenter's console",
            publishes=[
                Flow(web_key("frame"), CameraFrame, browser=True),
                Flow(web_key("audio"), MicAudio, browser=True),
                Flow(web_key("done"), AvatarDone, browser=True),
                Flow(CONTROL, ControlCommand, note="the console's buttons"),
            ],
            subscribes=[
                Flow(STEP, StepRecord),
                Flow(TABLES, LearnerTables, note="the console shows the learner's tables"),
                Flow(ACTION, ActionCommand),
                Flow(CONTROL, ControlCommand),
                *(Flow(cue.key, AvatarCue, browser=True, note="for the avatar page") for cue in cues),
            ],
            asks=[Flow(TABLES, LearnerTables, note="the learner's tables when its token comes up")],
            tokens=[Flow(f"{AVATAR}/alive", browser=True, note="while an avatar page is connected")],
            watches=[Flow(ANY_ALIVE, note="the console shows who is up")],
        ),
        _service(
            "learner",
            "learner",
            "FRAC-Q-learning: chooses each action, asks the sensors, scores the step",
            identity="learner",
            publishes=[
                Flow(ACTION, ActionCommand),
                *(Flow(sense_key(s.name), SenseRequest) for s in sensors),
                Flow(STEP, StepRecord),
                Flow(TABLES, LearnerTables),
            ],
            subscribes=[
                *(Flow(reading_key(s.name, s.service), s.reading) for s in sensors),
                *(Flow(done_key(a.name), ActuatorDone) for a in actuators),
                Flow(CONTROL, ControlCommand, note="pause, resume, stop, markers"),
            ],
            answers=[Flow(TABLES, LearnerTables, note="its tables now, for a console opened late")],
            watches=[Flow(ANY_ALIVE, note="a step waits only for services that are up")],
            awaits_listeners=True,
        ),
    )


def _tool(
    name: str,
    module: str,
    summary: str,
    publishes: Iterable[Flow] = (),
    subscribes: Iterable[Flow] = (),
    asks: Iterable[Flow] = (),
    tokens: Iterable[Flow] = (),
    watches: Iterable[Flow] = (),
) -> ServiceSpec:
    """A ``manami`` command that joins the bus; it runs where the operator is, with the PC's identity."""
    return ServiceSpec(
        name,
        "tool",
        module,
        "learner",
        publishes=tuple(publishes),
        subscribes=tuple(subscribes),
        asks=tuple(asks),
        tokens=tuple(tokens),
        watches=tuple(watches),
        summary=summary,
    )


_ANY = "whatever its user names"
#: the tools that join a robot's bus (``manami <name>``); not started by ``manami up``
TOOLS: tuple[ServiceSpec, ...] = (
    _tool(
        "foxglove",
        "services.foxglove.command",
        "a live view in Foxglove; its service calls are operator controls",
        publishes=[Flow(CONTROL, ControlCommand, note="pause, resume, stop, rest, markers")],
        subscribes=[Flow(EVERYTHING)],
        watches=[_WATCH_ALL],
    ),
    _tool(
        "inject",
        "services.tools.inject",
        "publishes a script of timed, typed messages",
        publishes=[Flow(EVERYTHING, note=f"the script's keys: {_ANY}, control/command for one")],
        tokens=[Flow(ANY_ALIVE, note="the tokens of the services the script plays")],
    ),
    _tool("echo", "services.tools.echo", "prints the messages on a key", subscribes=[Flow(EVERYTHING, note=_ANY)]),
    _tool("record", "services.tools.record", "records a robot's messages to MCAP", subscribes=[Flow(EVERYTHING)]),
    _tool("replay", "services.tools.replay", "publishes a recording again", publishes=[Flow(EVERYTHING, note=_ANY)]),
    _tool(
        "faults",
        "services.faults.command",
        "kills, restarts, cuts and fuzzes a robot's processes for real",
        publishes=[Flow(EVERYTHING, note="the hostile scenario: bad payloads on every key a service hears")],
        subscribes=[Flow(EVERYTHING, note="it follows the session")],
        asks=[Flow(EVERYTHING, note="the hostile scenario: junk gets on every queryable")],
        tokens=[Flow(ANY_ALIVE, note="the hostile scenario: tokens of services that do not exist")],
    ),
    _tool(
        "status",
        "services.tools.status",
        "asks the services what they received and dropped",
        asks=[Flow(ANY_STATUS, ServiceStatus)],
        watches=[_WATCH_ALL],
    ),
)


def listeners(key: str, services: Iterable[ServiceSpec]) -> tuple[ServiceSpec, ...]:
    """The services that subscribe to ``key`` by name (a wildcard subscription, a tool's ``**``, does not count)."""
    return tuple(s for s in services if any(f.key == key for f in s.subscribes))


def publishers(key: str, services: Iterable[ServiceSpec]) -> tuple[ServiceSpec, ...]:
    """The services that put on ``key`` by name (a tool that puts on what its user names does not count)."""
    return tuple(s for s in services if any(f.key == key for f in s.publishes))


def foreign_keys(spec: ServiceSpec) -> tuple[Flow, ...]:
    """What ``spec`` puts on, or holds a token on, outside its own prefix (the console's controls,
    the web service's avatar token, a tool's keys)."""
    return tuple(f for f in (*spec.publishes, *spec.tokens) if not f.key.startswith(f"{spec.name}/"))


def launch_order(services: tuple[ServiceSpec, ...]) -> tuple[str, ...]:
    """The order to start ``services`` in: the router first (every other process connects to it),
    then the table's order, except that a service that ``awaits_listeners`` starts after every
    service that subscribes to what it puts (the learner last). ``ValueError`` on a cycle."""
    routers = {s.name for s in services if s.kind == "router"}
    after: dict[str, set[str]] = {}
    for spec in services:
        waits = set() if spec.kind == "router" else set(routers)
        if spec.awaits_listeners:
            waits |= {listener.name for f in spec.publishes for listener in listeners(f.key, services)}
        after[spec.name] = waits - {spec.name}
    order: list[str] = []
    remaining = list(services)
    while remaining:
        ready = next((s for s in remaining if after[s.name] <= set(order)), None)
        if ready is None:
            raise ValueError(f"the services wait for each other: {[s.name for s in remaining]}")
        order.append(ready.name)
        remaining.remove(ready)
    return tuple(order)


#: the robot's services, in launch order (``launch_order`` gives the same: tests/protocol checks it)
SERVICES: tuple[ServiceSpec, ...] = service_table()
#: everything that joins a robot's bus: its services and the tools
BUS: tuple[ServiceSpec, ...] = SERVICES + TOOLS


def names(services: tuple[ServiceSpec, ...] = SERVICES, *kinds: Kind) -> tuple[str, ...]:
    """The names of ``services`` (of ``kinds`` only, when given), in table order."""
    return tuple(s.name for s in services if not kinds or s.kind in kinds)


def service(name: str, services: tuple[ServiceSpec, ...] = SERVICES) -> ServiceSpec:
    for spec in services:
        if spec.name == name:
            return spec
    raise KeyError(f"no service {name!r}; the services are {list(names(services))}")


SERVICE_NAMES: tuple[str, ...] = names()
SENSOR_SERVICES: tuple[str, ...] = names(SERVICES, "sensor")
ACTUATOR_SERVICES: tuple[str, ...] = names(SERVICES, "actuator")
#: the services on the robot around the learner (the participant stands in for the person)
ROBOT_SERVICES: tuple[str, ...] = names(SERVICES, "sensor", "actuator", "participant")
#: the services that put on keys (the router does not): the learner first, then the robot's
PUBLISHERS: tuple[str, ...] = (*names(SERVICES, "learner"), *ROBOT_SERVICES, *names(SERVICES, "web"))
#: what ``manami up`` starts by default: every service but the browser body's web service
UP_SERVICES: tuple[str, ...] = tuple(s for s in SERVICE_NAMES if s != "web")
#: the services a step needs by default (the learner's ``wait_for``): those that put what it hears of a step
STEP_SERVICES: tuple[str, ...] = tuple(
    dict.fromkeys(
        p.name for f in service("learner").subscribes if f.key != CONTROL for p in publishers(f.key, SERVICES)
    )
)
