"""One machine's seat on a robot's bus, driven a line at a time: the sessions of the stranger scenario.

    ip netns exec NAMESPACE python -m services.faults.seat

It reads one JSON command a line on stdin (``{"op": ..., "as": SESSION, ...}``) and writes one JSON
answer a line on stdout (``{"ok": true, ...}`` or ``{"ok": false, "error": ...}``); it ends when stdin
closes. Payloads are base64. The ops:

- ``open``: a session, with ``tls`` (an identity's folder: a manami client session, ``protocol.bus``)
  and ``connect``, or ``config`` (raw zenoh config entries: a stranger's own)
- ``subscribe`` / ``watch``: collect what is put on ``key`` / the liveliness tokens of ``key`` (history too)
- ``token`` / ``untoken``: hold / drop a liveliness token on ``key``
- ``answer``: a queryable on ``key`` replying ``payload``
- ``put``: put each of ``payloads`` on ``key``
- ``get`` / ``alive``: a get / a liveliness get on ``key``: the replies (``[key, payload]``)
- ``heard``: everything collected so far, ``[key, kind, payload]``; ``links``: routers and peers linked
"""

from __future__ import annotations

import base64
import json
import sys
import threading
from typing import Any

import zenoh

from protocol.bus import BusSettings, open_session
from protocol.tls import TlsSettings, insert_entries

GET_TIMEOUT = 2.0  # a denied get is answered at once (empty); an allowed one in milliseconds


def _b64(data: bytes) -> str:
    return base64.b64encode(data).decode()


class Seat:
    """The sessions of one seat, by name, and what each has heard."""

    def __init__(self) -> None:
        self.sessions: dict[str, zenoh.Session] = {}
        self.heard: dict[str, list[list[str]]] = {}
        self.tokens: dict[tuple[str, str], zenoh.LivelinessToken] = {}
        self.kept: list[Any] = []  # subscribers and queryables live as long as the seat
        self.lock = threading.Lock()

    def collector(self, name: str) -> zenoh.handlers.Callback[zenoh.Sample]:
        def collect(sample: zenoh.Sample) -> None:
            with self.lock:
                self.heard[name].append([str(sample.key_expr), str(sample.kind), _b64(sample.payload.to_bytes())])

        return zenoh.handlers.Callback(collect, indirect=False)

    def run(self, command: dict[str, Any]) -> dict[str, Any]:
        name: str = command["as"]
        op: str = command["op"]
        if op == "open":
            if "config" in command:
                config = zenoh.Config()
                insert_entries(config, command["config"])
                session = zenoh.open(config)
            else:
                tls = TlsSettings(dir=command["tls"])
                session = open_session(BusSettings(mode="client", connect=(command["connect"],), tls=tls))
            self.sessions[name] = session
            self.heard[name] = []
            return {}
        session = self.sessions[name]
        key: str = command.get("key", "")
        if op == "subscribe":
            self.kept.append(session.declare_subscriber(key, self.collector(name)))
        elif op == "watch":
            self.kept.append(session.liveliness().declare_subscriber(key, self.collector(name), history=True))
        elif op == "token":
            self.tokens[(name, key)] = session.liveliness().declare_token(key)
        elif op == "untoken":
            self.tokens.pop((name, key)).undeclare()
        elif op == "answer":
            payload = base64.b64decode(command["payload"])
            self.kept.append(session.declare_queryable(key, lambda query: query.reply(query.key_expr, payload)))
        elif op == "put":
            for payload in command["payloads"]:
                session.put(key, base64.b64decode(payload), congestion_control=zenoh.CongestionControl.BLOCK)
        elif op in ("get", "alive"):
            getter = session.get if op == "get" else session.liveliness().get
            replies = [
                [str(reply.ok.key_expr), _b64(reply.ok.payload.to_bytes())]
                for reply in getter(key, timeout=GET_TIMEOUT)
                if reply.ok is not None
            ]
            return {"replies": replies}
        elif op == "heard":
            with self.lock:
                return {"heard": list(self.heard[name])}
        elif op == "links":
            return {"routers": len(list(session.info.routers_zid())), "peers": len(list(session.info.peers_zid()))}
        else:
            raise ValueError(f"no seat command {op!r}")
        return {}

    def close(self) -> None:
        for token in self.tokens.values():
            token.undeclare()
        for session in self.sessions.values():
            session.close()


def main() -> int:
    seat = Seat()
    try:
        for line in sys.stdin:
            try:
                answer = {"ok": True, **seat.run(json.loads(line))}
            except Exception as exc:  # the driver decides what a refusal means (a stranger's open fails)
                answer = {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
            sys.stdout.write(json.dumps(answer) + "\n")
            sys.stdout.flush()
    finally:
        seat.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
