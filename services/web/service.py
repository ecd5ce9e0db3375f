"""The web service process: the ASGI app on uvicorn (in a thread of its own) and the bus.

What the avatar page sends is checked (``PageGate``) and put on ``web/frame``, ``web/audio`` and
``web/done``; the browser back-ends' cues (``motion/cue``, ``voice/cue``) go to every open avatar
page. While at least one avatar page is connected the service holds the ``avatar`` liveliness
token (a learner with ``begin_with = ["avatar"]`` waits for it). The console is sent the session's
state (``ConsoleView``) after every change, and its buttons become ControlCommands. The learner's
tables are what it puts on ``learner/tables``, and its answer to a get on it each time its token comes
up (this service started late, or the learner restarted or resumed).
"""

from __future__ import annotations

import asyncio
import logging
import socket
import sys
import threading
import time
from pathlib import Path
from typing import Any

import zenoh

from protocol import keys
from protocol.bus import declare_alive, is_loopback
from protocol.catalogue import load_catalogue
from protocol.codec import MAX_PAYLOAD, BadPayload, encode_json
from protocol.messages import (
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
from services.web.settings import WebConfig
from services.common.fleet_node import FleetNode, robot_node
from services.common.service import wait_for_stop
from services.web.app import Client, dumps, make_app
from services.web.core import (
    ConsoleView,
    CueGate,
    PageGate,
    ServedAt,
    control_from_console,
    new_token,
    parse_listen,
)

log = logging.getLogger(__name__)

#: how long a get of the learner's tables waits for its answer
TABLES_TIMEOUT = 5.0
#: the largest WebSocket message the server reads at all (bigger: the connection is closed, 1009);
#: each socket drops and counts anything over its own limit below it (core.AVATAR_LIMITS, CONSOLE_LIMITS)
WS_MAX_SIZE = 4 * MAX_PAYLOAD
START_TIMEOUT = 20.0


class BusBridge:
    """What the app calls (server thread) and what the bus calls (Zenoh's threads), in one place."""

    def __init__(self, node: FleetNode, config: WebConfig, view: ConsoleView) -> None:
        web = config.web
        self.node, self.robot, self.view = node, config.robot, view
        self.token = web.token or new_token()
        self.avatar_token = web.avatar_token or new_token()
        host, port = parse_listen(web.listen)
        hostname = socket.gethostname()
        self.served = ServedAt(host, port, web.origins, (hostname, f"{hostname}.local"))
        self.voices_dir = Path(web.voices_dir)
        self.page_settings = {
            "fps": web.fps,
            "width": web.frame_width,
            "height": web.frame_height,
            "quality": web.jpeg_quality,
            "robot": config.robot,
            "camera": web.camera,
        }
        self.gate = PageGate(config.robot, camera=web.camera)
        self.cues = CueGate(view.catalogue)
        #: the key each message of the avatar page goes on
        self.avatar_keys: dict[type, str] = {
            CameraFrame: keys.web(config.robot, "frame"),
            MicAudio: keys.web(config.robot, "audio"),
            AvatarDone: keys.web(config.robot, "done"),
        }
        self.controls = keys.control(config.robot)
        for key in (*self.avatar_keys.values(), self.controls):
            node.publishes(key)
        self.loop: asyncio.AbstractEventLoop | None = None
        self.lock = threading.Lock()
        self.avatars: set[Client] = set()
        self.consoles: set[Client] = set()
        self._avatar_token: zenoh.LivelinessToken | None = None

    # --- from the server's loop -------------------------------------------------------------
    def avatar_joined(self, client: Client) -> None:
        self.loop = asyncio.get_running_loop()
        self.avatars.add(client)
        if self._avatar_token is None:
            self._avatar_token = declare_alive(self.node.session, self.robot, keys.AVATAR)
            log.info("web: an avatar page connected")

    def avatar_left(self, client: Client) -> None:
        self.avatars.discard(client)
        if not self.avatars and self._avatar_token is not None:
            self._avatar_token.undeclare()
            self._avatar_token = None
            log.info("web: no avatar page is connected now")

    def from_avatar(self, data: bytes | str) -> None:
        try:
            message = self.gate.admit(data)
        except BadPayload as exc:
            self.drop("ws/avatar", str(exc))
            return
        self.node.counters.receive("ws/avatar")
        self.node.put(self.avatar_keys[type(message)], message)

    def console_joined(self, client: Client) -> None:
        self.loop = asyncio.get_running_loop()
        self.consoles.add(client)
        with self.lock:
            client.send(dumps(self.view.snapshot()))

    def console_left(self, client: Client) -> None:
        self.consoles.discard(client)

    def from_console(self, data: str) -> None:
        try:
            command = control_from_console(data, self.robot, self.node.last_step.get(self.robot, 0))
        except BadPayload as exc:
            self.drop("ws/console", str(exc))
            return
        self.node.counters.receive("ws/console")
        self.node.put(self.controls, command)
        log.info("web: the console sent %s%s", command.command, f" {command.note!r}" if command.note else "")
        warning = marker_warning(command.note) if command.command == "marker" else None
        if warning is not None:
            log.warning("web: %s", warning)

    def drop(self, where: str, reason: str) -> None:
        self.node.counters.drop(where, reason)

    # --- from the bus ---------------------------------------------------------------------------
    def _soon(self, callback: Any, *args: Any) -> None:
        loop = self.loop
        if loop is not None and not loop.is_closed():
            try:
                loop.call_soon_threadsafe(callback, *args)
            except RuntimeError:  # the loop closed under us: the service is stopping
                pass

    def _push_console(self) -> None:
        if not self.consoles:
            return
        with self.lock:
            text = dumps(self.view.snapshot())
        for client in list(self.consoles):
            client.send(text)

    def _push_avatars(self, text: str) -> None:
        for client in list(self.avatars):
            client.send(text)

    def changed(self, update: Any, *args: Any) -> None:
        with self.lock:
            update(*args)
        self._soon(self._push_console)

    def on_record(self, record: StepRecord) -> None:
        self.node.stepped(self.robot, record.step)  # its status's step, and a console command's that names none
        self.changed(self.view.on_record, record)

    def on_alive(self, service: str, up: bool) -> None:
        self.changed(self.view.on_alive, service, up)
        if service == "learner" and up:
            # its tables as they are now (a Zenoh thread must not wait for an answer: one of its own)
            threading.Thread(target=self.ask_tables, name="web-tables", daemon=True).start()

    def ask_tables(self) -> None:
        """The learner's tables by a get: the console opened, or the learner came up, between its steps."""
        with self.lock:
            heard = self.view.tables_heard
        try:
            tables = self.node.fetch(keys.tables(self.robot), LearnerTables, "", TABLES_TIMEOUT)
        except zenoh.ZError:  # the session closed: the service is stopping
            return
        if tables is not None and tables.robot == self.robot:
            self.changed(self.view.on_tables, tables, heard)

    def on_cue(self, cue: AvatarCue) -> None:
        try:
            admitted = self.cues.admit(cue)
        except BadPayload as exc:
            self.drop(keys.cue(self.robot, cue.part), str(exc))
            return
        self._soon(self._push_avatars, encode_json(admitted).decode())


def address_line(
    page: str, address: str, token: str, field: str, configured: bool, terminal: bool | None = None
) -> str:
    """A page's address as the service prints it (``page``: the avatar, the console; ``field``: the
    config field of its token). The whole address (its token too) only to a terminal: under ``manami
    up`` and systemd its output is a log file or the journal, which keeps no secret (``manami up``
    prints the whole addresses on its own terminal)."""
    if sys.stdout.isatty() if terminal is None else terminal:
        return f"{page}: {address}?token={token}"
    where = field if configured else f"a new token, shown on a terminal only: set {field} to know it"
    return f"{page}: {address}?token=... (the token is not logged: {where})"


def main(config: WebConfig, stop: threading.Event) -> int:
    import uvicorn

    host, port = parse_listen(config.web.listen)
    if not is_loopback(f"tcp/{host}:{port}") and host not in ("localhost",):
        log.warning(
            "web: listening on %s: the pages can be reached from other machines (each still needs its token)",
            config.web.listen,
        )
    catalogue = load_catalogue(config.catalogue)
    view = ConsoleView(catalogue)
    with robot_node("web", config) as node:
        bridge = BusBridge(node, config, view)
        robot = config.robot
        node.subscribe(keys.step(robot), StepRecord, bridge.on_record)
        node.subscribe(keys.tables(robot), LearnerTables, lambda t: bridge.changed(view.on_tables, t))
        node.subscribe(keys.action(robot), ActionCommand, lambda c: bridge.changed(view.on_action, c))
        node.subscribe(keys.control(robot), ControlCommand, lambda c: bridge.changed(view.on_control, c))
        for service in keys.ACTUATOR_SERVICES:
            node.subscribe(keys.cue(robot, service), AvatarCue, bridge.on_cue)
        watched = node.watch_services(robot, bridge.on_alive)
        server = uvicorn.Server(
            uvicorn.Config(
                make_app(bridge),
                host=host,
                port=port,
                log_level="warning",
                ws="websockets-sansio",
                ws_max_size=WS_MAX_SIZE,
                lifespan="off",
                access_log=False,
            )
        )
        thread = threading.Thread(target=server.run, name="web-server", daemon=True)
        thread.start()
        deadline = time.monotonic() + START_TIMEOUT
        while not server.started and thread.is_alive() and time.monotonic() < deadline and not stop.is_set():
            time.sleep(0.02)
        if not server.started:
            server.should_exit = True
            raise RuntimeError(f"web: cannot serve on {config.web.listen} (in use? see the log above)")
        web = config.web
        avatar = address_line(
            "avatar", f"http://{host}:{port}/", bridge.avatar_token, "web.avatar_token", bool(web.avatar_token)
        )
        print(avatar, flush=True)
        print(
            address_line("console", f"http://{host}:{port}/console", bridge.token, "web.token", bool(web.token)),
            flush=True,
        )
        node.add(robot)  # its token now means it is ready: it listens and serves its pages
        wait_for_stop(stop)
        server.should_exit = True
        thread.join(timeout=5)
        log.info("web: stopped; watched %s", sorted(watched.current()))
    return 0
