"""The router's access control (ACL), generated from the service table (pure: no files).

One identity per service of each robot (CN ``<service>.<robot>``, ``service_common_name``) and one per
learner host (CN the host's name; the operator's tools run there too). Each identity may send
(``ingress``) exactly its row's ``rights()`` under ``manami/<robot>/`` (a learner host: under every
robot's), and is delivered (``egress``) exactly its row's ``deliveries()``: what it subscribes to, the
gets on its queryables, the replies to its gets, the tokens it watches. So robot B's services can
neither forge nor read robot A's keys, each service puts only what the table says it publishes, and
camera frames reach only the services that subscribe to them by name. Stop, pause and rest
(``control/command``) go from the console (the web service) and the learner host to whoever hears them.
A tool's wildcard sends (``inject``'s, ``replay``'s, ``faults``' ``**``) are not granted: over TLS a
learner host sends only the table's keys. Routers of a fleet (CN ``manami-router``) relay what
another router let in. Anything else is denied.
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Sequence
from typing import Any

from protocol import keys
from protocol.messages import is_robot_id
from protocol.services import ACL_MESSAGES, ANY_STATUS, BUS, SERVICES, EVERYTHING, Part, ServiceSpec
from services.common.identities import ROUTER_COMMON_NAME, service_common_name

#: the parts of a row that send something of the process's own (a wildcard there is a tool's "any key")
_SENDING: frozenset[Part] = frozenset({"publishes", "tokens", "answers", "asks"})
#: the robot's services with identities of their own (the router has none: the ACL is its own)
ROBOT_IDENTITIES: tuple[ServiceSpec, ...] = tuple(s for s in SERVICES if s.identity == "robot")
#: what runs with a learner host's identity: the learner and the operator's tools
LEARNER_HOST_ROWS: tuple[ServiceSpec, ...] = tuple(s for s in BUS if s.identity == "learner")


def check_names(robots: Sequence[str], learners: Sequence[str]) -> None:
    """Raise ``ValueError`` naming a bad, repeated or shared name (a CN must name one identity)."""
    if not robots:
        raise ValueError("--robots: no robot named")
    seen: dict[str, str] = {}
    for kind, names in (("robot", robots), ("learner host", learners)):
        for name in names:
            if not is_robot_id(name):
                raise ValueError(
                    f"{kind} name {name!r}: use 1-64 letters, digits, '-' or '_' (it is the robot id"
                    " on the bus and the certificate's common name)"
                )
            if name == ROUTER_COMMON_NAME:
                raise ValueError(f"{kind} name {name!r} is the routers' identity")
            if name in seen:
                what = "twice" if seen[name] == kind else f"as a {seen[name]} and as a {kind}"
                raise ValueError(f"{name!r} is named {what}: each identity needs its own name")
            seen[name] = kind


def granted(spec: ServiceSpec) -> dict[str, tuple[str, ...]]:
    """``spec.rights()`` less a tool's wildcard sends, but for ``*/status`` (``manami status``)."""
    out: dict[str, list[str]] = {}
    for part, flow in spec.flows():
        if spec.kind == "tool" and flow.wildcard and part in _SENDING and flow.key != ANY_STATUS:
            continue
        for message in ACL_MESSAGES[part]:
            grant = out.setdefault(message, [])
            if flow.key not in grant:
                grant.append(flow.key)
    return {message: tuple(keys) for message, keys in out.items() if keys}


def _merged(rows: Sequence[ServiceSpec], of: str) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for row in rows:
        wanted = granted(row)
        if of == "egress":  # and no reply to a get it may not send
            wanted = row.deliveries(BUS) | {"reply": wanted.get("query", ())}
        for message, relative in wanted.items():
            grant = out.setdefault(message, [])
            grant += [key for key in relative if key not in grant]
    return out


def _rules(subject: str, robot: str, rows: Sequence[ServiceSpec]) -> Iterator[dict[str, Any]]:
    """The allow rules of one identity: one per flow and set of keys, its messages together."""
    for flow in ("ingress", "egress"):
        by_keys: dict[tuple[str, ...], list[str]] = {}
        for message, relative in _merged(rows, flow).items():
            if not relative:
                continue
            by_keys.setdefault(tuple(f"{keys.ROOT}/{robot}/{key}" for key in relative), []).append(message)
        if flow == "egress":
            # told who listens to what it may put: without it a zenoh 1.10 declared publisher sends its
            # first put and then drops the rest at the source. It says who listens, never what is said:
            # any subscription of its robot's keys, and a fleet learner host's of every robot's (its
            # ``manami/*/audio/talk`` is included by no rule of one robot's keys)
            told = [f"{keys.ROOT}/{robot}/{EVERYTHING}"]
            told += [f"{keys.ROOT}/*/{f.key}" for row in rows for f in row.publishes if robot != "*"]
            by_keys.setdefault(tuple(dict.fromkeys(told)), []).append("declare_subscriber")
        for n, (key_exprs, messages) in enumerate(by_keys.items()):
            yield {
                "id": f"{subject}-{flow}-{n}",
                "permission": "allow",
                "flows": [flow],
                "messages": messages,
                "key_exprs": list(key_exprs),
            }


def access_control(robots: Sequence[str], learners: Sequence[str], *, relay: bool = False) -> dict[str, Any]:
    """The ``access_control`` section for a router of ``robots`` served by the learner hosts ``learners``.

    ``relay``: routers of a fleet (CN ``manami-router``) may pass on anything under ``manami/``, which
    the router that let it in has checked.
    """
    check_names(robots, learners)
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []

    def add(subject: str, robot: str, rows: Sequence[ServiceSpec]) -> None:
        mine = list(_rules(subject, robot, rows))
        rules.extend(mine)
        subjects.append({"id": subject, "cert_common_names": [subject]})
        policies.append({"id": subject, "rules": [r["id"] for r in mine], "subjects": [subject]})

    for robot in robots:
        for spec in ROBOT_IDENTITIES:
            add(service_common_name(spec.name, robot), robot, [spec])
    for host in learners:
        add(host, "*", LEARNER_HOST_ROWS)
    if relay:
        everything = f"{keys.ROOT}/{EVERYTHING}"
        relayed = sorted({m for messages in ACL_MESSAGES.values() for m in messages} | {"delete"})
        rules.append(
            {"id": "routers-relay", "permission": "allow", "flows": ["ingress", "egress"], "messages": relayed,
             "key_exprs": [everything]}
        )  # fmt: skip
        subjects.append({"id": "routers", "cert_common_names": [ROUTER_COMMON_NAME]})
        policies.append({"id": "routers", "rules": ["routers-relay"], "subjects": ["routers"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def router_config_text(robots: Sequence[str], learners: Sequence[str]) -> str:
    """A zenoh config file holding a fleet's ACL (``router.access_control`` names it)."""
    acl = json.dumps(access_control(robots, learners, relay=True), indent=2)
    return (
        f"// The fleet's router access control, generated from the service table by `manami certs --robots"
        f" {','.join(robots)} --learners {','.join(learners)}`.\n"
        "// Run the router with it: manami run router --set router.access_control=THIS_FILE --set bus.tls.dir=DIR/router\n"
        f'{{\n  mode: "router",\n  access_control: {acl},\n}}\n'
    )
