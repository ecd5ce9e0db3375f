"""The raw Zenoh chain of one interaction step, for ``bench.bus_step`` to compare manami's step with.

Seven peer processes (learner, motion, voice, participant, audio, range, vision) and a router, as
``manami up`` starts them, pass the same 16 one-way messages a step does, with payloads of the same
sizes: the action to motion, voice and the participant; two done reports; the participant's response
to the three sensors; three sense requests and three readings, one after the other; the step record.
Every process is a Zenoh peer with ``transport/unicast/lowlatency``; every message is handled in a
callback on Zenoh's thread (``indirect=False``); the learner appends the record to a file and
fsyncs it before it publishes it and begins the next step. Nothing is decoded: this is the bus's
own cost, and the floor manami's step is measured against.

``python -m bench._raw_chain ROLE ENDPOINT PREFIX [STEPS RECORD_FILE]``; the learner prints one
``time.monotonic()`` a step, after its record is durable.
"""

from __future__ import annotations

import json
import os
import sys
import threading
import time

import zenoh

ROLES = ("router", "motion", "voice", "participant", "audio", "range", "vision", "learner")
SENSORS = {"audio": "talk", "range": "distance", "vision": "emotion"}
# payload sizes of manami's messages (msgpack): action command, done, response, sense, reading, record
SIZES = {"action": 153, "done": 70, "response": 142, "sense": 78, "reading": 60, "record": 248}


def config(role: str, endpoint: str) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("router" if role == "router" else "peer"))
    if role == "router":
        conf.insert_json5("listen/endpoints", json.dumps([endpoint]))
    else:
        conf.insert_json5("listen/endpoints", json.dumps(["tcp/127.0.0.1:0"]))
        conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "true")
    conf.insert_json5(
        "scouting/gossip/autoconnect_strategy", json.dumps({"peer": {"to_router": "always", "to_peer": "greater-zid"}})
    )
    conf.insert_json5("transport/unicast/lowlatency", "true")
    conf.insert_json5("transport/unicast/qos/enabled", "false")
    return conf


def main(argv: list[str]) -> int:
    role, endpoint, prefix = argv[:3]
    session = zenoh.open(config(role, endpoint))
    block = zenoh.CongestionControl.BLOCK

    def pub(key: str) -> zenoh.Publisher:
        return session.declare_publisher(f"{prefix}/{key}", congestion_control=block)

    def sub(key: str, callback: object) -> None:
        session.declare_subscriber(f"{prefix}/{key}", zenoh.handlers.Callback(callback, indirect=False))

    if role in ("motion", "voice"):
        done = pub(f"{role}/done")
        payload = bytes(SIZES["done"])
        sub("learner/action", lambda sample: done.put(payload))
    elif role == "participant":
        response = pub("participant/response")
        payload = bytes(SIZES["response"])
        sub("learner/action", lambda sample: response.put(payload))
    elif role in SENSORS:
        reading = pub(f"{role}/{SENSORS[role]}")
        payload = bytes(SIZES["reading"])
        sub("participant/response", lambda sample: None)  # kept for its step, as the simulated back-end does
        sub(f"learner/sense/{SENSORS[role]}", lambda sample: reading.put(payload))
    elif role == "learner":
        return learner(session, pub, sub, int(argv[3]), argv[4])
    liveliness = session.liveliness().declare_token(f"{prefix}/{role}/alive")
    print("ready", flush=True)
    sys.stdin.read()  # until the benchmark closes our stdin
    liveliness.undeclare()
    session.close()
    return 0


def learner(session: zenoh.Session, pub: object, sub: object, steps: int, record_path: str) -> int:
    action, record = pub("learner/action"), pub("learner/step")  # type: ignore[operator]
    sense = {sensor: pub(f"learner/sense/{sensor}") for sensor in SENSORS.values()}  # type: ignore[operator]
    order = list(SENSORS.values())
    payloads = {kind: bytes(size) for kind, size in SIZES.items()}
    log = open(record_path, "ab")  # noqa: SIM115 (closed at the end)
    finished = threading.Event()
    state = {"step": 0, "done": 0, "sensor": 0}
    times: list[float] = []
    lock = threading.Lock()

    def begin() -> None:
        state["step"] += 1
        state["done"] = state["sensor"] = 0
        action.put(payloads["action"])

    def on_done(sample: zenoh.Sample) -> None:
        with lock:
            state["done"] += 1
            if state["done"] == 2:
                sense[order[0]].put(payloads["sense"])

    def on_reading(sample: zenoh.Sample) -> None:
        with lock:
            state["sensor"] += 1
            if state["sensor"] < len(order):
                sense[order[state["sensor"]]].put(payloads["sense"])
                return
            log.write(payloads["record"] + b"\n")
            log.flush()
            os.fsync(log.fileno())
            record.put(payloads["record"])
            times.append(time.monotonic())
            if state["step"] >= steps:
                finished.set()
            else:
                begin()

    for service in ("motion", "voice"):
        sub(f"{service}/done", on_done)  # type: ignore[operator]
    for service, sensor in SENSORS.items():
        sub(f"{service}/{sensor}", on_reading)  # type: ignore[operator]
    prefix = str(action.key_expr).rsplit("/learner/", 1)[0]
    # every other process's token, and their subscribers matched, before the first step
    wanted = {"motion", "voice", "participant", *SENSORS}
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        alive = {str(r.ok.key_expr).split("/")[-2] for r in session.liveliness().get(f"{prefix}/*/alive") if r.ok}
        if (
            wanted <= alive
            and action.matching_status.matching
            and all(p.matching_status.matching for p in sense.values())
        ):
            break
        time.sleep(0.05)
    time.sleep(0.5)  # the peer mesh forms a moment after the tokens are seen
    with lock:
        begin()
    if not finished.wait(300):
        print(f"stalled at step {state['step']}", file=sys.stderr)
        return 1
    log.close()
    for moment in times:
        print(f"{moment:.6f}")
    session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
