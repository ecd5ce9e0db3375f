"""The ASGI app: Starlette routes for the two pages, their assets, the voice files and two
WebSockets, over a ``Bridge`` to the bus (services.web.service) that it only calls."""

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

from services.web.core import token_ok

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


class Bridge(Protocol):
    token: str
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
    async def avatar_page(request: Request) -> Response:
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
        return JSONResponse(bridge.page_settings)

    async def voice(request: Request) -> Response:
        name = request.path_params["name"]
        path = bridge.voices_dir / name
        if not VOICE_NAME.match(name) or not path.is_file():
            return PlainTextResponse(f"no voice file {name!r}", status_code=404)
        return FileResponse(path, media_type="audio/wav")

    async def serve(socket: WebSocket, client: Client, joined: Any, left: Any, receive: Any) -> None:
        pump = asyncio.create_task(client.pump())
        joined(client)
        try:
            while True:
                message = await socket.receive()
                if message["type"] == "websocket.disconnect":
                    break
                data = message.get("bytes") if message.get("bytes") is not None else message.get("text")
                if data is not None:
                    receive(data)
        except WebSocketDisconnect:
            pass
        finally:
            left(client)
            pump.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await pump

    async def avatar_socket(socket: WebSocket) -> None:
        await socket.accept()
        await serve(
            socket, Client(socket, "avatar", bridge), bridge.avatar_joined, bridge.avatar_left, bridge.from_avatar
        )

    async def console_socket(socket: WebSocket) -> None:
        if not token_ok(socket.query_params.get("token"), bridge.token):
            await socket.close(code=1008, reason="wrong or missing token")
            return
        await socket.accept()

        def receive(data: bytes | str) -> None:
            if isinstance(data, bytes):
                bridge.drop("ws/console", "a console sends text, not bytes")
            else:
                bridge.from_console(data)

        await serve(socket, Client(socket, "console", bridge), bridge.console_joined, bridge.console_left, receive)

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
