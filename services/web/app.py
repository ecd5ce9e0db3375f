"""The ASGI app: Starlette routes for the two pages, their assets, the voice files and two
WebSockets, over a ``Bridge`` to the bus (services.web.service) that it only calls. Each page needs
its own token; each socket is opened, bounded and closed by the rules of services.web.core
(``socket_refusal``, ``MessageGuard``)."""

from __future__ import annotations

import asyncio
import contextlib
import importlib.resources
import json
import re
from pathlib import Path
from typing import Any, Protocol

from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, PlainTextResponse, Response
from starlette.routing import Route, WebSocketRoute
from starlette.websockets import WebSocket, WebSocketDisconnect

from protocol.codec import BadPayload
from services.web.core import (
    AVATAR_LIMITS,
    CONSOLE_LIMITS,
    MessageGuard,
    ServedAt,
    SocketLimits,
    SocketOverrun,
    socket_refusal,
    token_ok,
)

ASSETS = {
    "avatar.html": "text/html",
    "console.html": "text/html",
    "avatar.js": "text/javascript",
    "console.js": "text/javascript",
    "microphone.js": "text/javascript",
    "style.css": "text/css",
}
VOICE_NAME = re.compile(r"^[A-Za-z0-9_-]{1,100}\.wav$")
#: what a client may fall behind by before the oldest unsent message is dropped
CLIENT_QUEUE = 16
TOKEN_REFUSED = (
    "this console needs its token: open the console address printed when manami started (/console?token=...)"
)
AVATAR_REFUSED = (
    "this avatar page needs its own token: open the avatar address printed when manami started (/?token=...)"
)
#: a socket closed for a policy's sake (its rate), as RFC 6455 numbers it
POLICY_VIOLATION = 1008


class Bridge(Protocol):
    token: str
    avatar_token: str
    served: ServedAt
    page_settings: dict[str, Any]
    voices_dir: Path

    def avatar_joined(self, client: Client) -> None: ...
    def avatar_left(self, client: Client) -> None: ...
    def from_avatar(self, data: bytes | str) -> None: ...
    def console_joined(self, client: Client) -> None: ...
    def console_left(self, client: Client) -> None: ...
    def from_console(self, data: str) -> None: ...
    def drop(self, where: str, reason: str) -> None: ...


class Client:
    """One connected page: what to send it, bounded (a page that stops reading loses the oldest)."""

    def __init__(self, socket: WebSocket, kind: str, bridge: Bridge) -> None:
        self.socket, self.kind, self.bridge = socket, kind, bridge
        self.outbox: asyncio.Queue[str] = asyncio.Queue(maxsize=CLIENT_QUEUE)

    def send(self, text: str) -> None:
        """From the server's loop: queue ``text``; a full queue drops its oldest (counted)."""
        if self.outbox.full():
            self.outbox.get_nowait()
            self.bridge.drop(f"ws/{self.kind}/out", "the page is not reading (frozen or too slow): oldest dropped")
        self.outbox.put_nowait(text)

    async def pump(self) -> None:
        while True:
            await self.socket.send_text(await self.outbox.get())


def asset(name: str) -> bytes:
    return importlib.resources.files("services.web").joinpath("static", name).read_bytes()


def make_app(bridge: Bridge) -> Starlette:
    open_now = {AVATAR_LIMITS.kind: 0, CONSOLE_LIMITS.kind: 0}

    async def avatar_page(request: Request) -> Response:
        if not token_ok(request.query_params.get("token"), bridge.avatar_token):
            return PlainTextResponse(AVATAR_REFUSED, status_code=403)
        return Response(asset("avatar.html"), media_type="text/html")

    async def console_page(request: Request) -> Response:
        if not token_ok(request.query_params.get("token"), bridge.token):
            return PlainTextResponse(TOKEN_REFUSED, status_code=403)
        return Response(asset("console.html"), media_type="text/html")

    async def static(request: Request) -> Response:
        name = request.path_params["name"]
        if name not in ASSETS:
            return PlainTextResponse(f"no asset {name!r}", status_code=404)
        return Response(asset(name), media_type=ASSETS[name], headers={"Cache-Control": "no-cache"})

    async def page_settings(request: Request) -> Response:
        if not token_ok(request.query_params.get("token"), bridge.avatar_token):
            return PlainTextResponse(AVATAR_REFUSED, status_code=403)
        return JSONResponse(bridge.page_settings)

    async def voice(request: Request) -> Response:
        name = request.path_params["name"]
        path = bridge.voices_dir / name
        if not VOICE_NAME.match(name) or not path.is_file():
            return PlainTextResponse(f"no voice file {name!r}", status_code=404)
        return FileResponse(path, media_type="audio/wav")

    async def opened(socket: WebSocket, limits: SocketLimits, expected: str) -> bool:
        """Accepts ``socket`` (counted open) unless its handshake is refused: then a 403 or 503 and its
        reason, counted and logged (rate-limited) under ``ws/<kind>/refused``, never with its token."""
        refused = socket_refusal(
            limits,
            socket.query_params.get("token"),
            expected,
            socket.headers.get("origin"),
            socket.url.scheme,
            socket.headers.get("host"),
            bridge.served,
            open_now[limits.kind],
        )
        if refused is None:
            open_now[limits.kind] += 1  # before any await: the check and the count are one step of the loop
            try:
                await socket.accept()
            except BaseException:
                open_now[limits.kind] -= 1
                raise
            return True
        status, reason = refused
        client = socket.client.host if socket.client else "an unknown address"
        bridge.drop(f"ws/{limits.kind}/refused", f"a socket from {client}: {reason} (HTTP {status})")
        await socket.send_denial_response(PlainTextResponse(reason, status_code=status))
        return False

    async def serve(
        socket: WebSocket, client: Client, limits: SocketLimits, joined: Any, left: Any, receive: Any
    ) -> None:
        guard = MessageGuard(limits)
        where = f"ws/{limits.kind}"
        pump = asyncio.create_task(client.pump())
        try:
            joined(client)
            while True:
                message = await socket.receive()
                if message["type"] == "websocket.disconnect":
                    break
                data = message.get("bytes") if message.get("bytes") is not None else message.get("text")
                if data is None:
                    continue
                try:
                    guard.admit(len(data) if isinstance(data, bytes) else len(data.encode()))
                except SocketOverrun as exc:
                    bridge.drop(where, f"{exc}: the socket is closed")
                    await socket.close(code=POLICY_VIOLATION, reason=str(exc))
                    break
                except BadPayload as exc:
                    bridge.drop(where, str(exc))
                    continue
                receive(data)
        except WebSocketDisconnect:
            pass
        finally:
            open_now[limits.kind] -= 1
            left(client)
            pump.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await pump

    async def avatar_socket(socket: WebSocket) -> None:
        if not await opened(socket, AVATAR_LIMITS, bridge.avatar_token):
            return
        client = Client(socket, "avatar", bridge)
        await serve(socket, client, AVATAR_LIMITS, bridge.avatar_joined, bridge.avatar_left, bridge.from_avatar)

    async def console_socket(socket: WebSocket) -> None:
        if not await opened(socket, CONSOLE_LIMITS, bridge.token):
            return

        def receive(data: bytes | str) -> None:
            if isinstance(data, bytes):
                bridge.drop("ws/console", "a console sends text, not bytes")
            else:
                bridge.from_console(data)

        client = Client(socket, "console", bridge)
        await serve(socket, client, CONSOLE_LIMITS, bridge.console_joined, bridge.console_left, receive)

    async def no_icon(request: Request) -> Response:
        return Response(status_code=204)

    return Starlette(
        routes=[
            Route("/", avatar_page),
            Route("/favicon.ico", no_icon),
            Route("/console", console_page),
            Route("/page.json", page_settings),
            Route("/static/{name}", static),
            Route("/voices/{name}", voice),
            WebSocketRoute("/ws/avatar", avatar_socket),
            WebSocketRoute("/ws/console", console_socket),
        ]
    )


def dumps(item: Any) -> str:
    return json.dumps(item, separators=(",", ":"))
