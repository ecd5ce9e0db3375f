"""The router's access control (ACL) for a fleet, generated from its identities (pure: no files).

Key expressions are ``manami/<robot>/<publisher>/<topic...>``. Each robot's identity (CN = the
robot id) may publish, answer and hold tokens only under its own robot's sensor and actuator
prefixes, so robot B cannot forge robot A's readings; only learner hosts may publish under
``learner/`` and ``control/`` (action commands, sense requests, step records, operator controls), of
any robot, so no robot can command another. Routers (CN ``manami-router``) relay what another
router's ACL has let in. Everyone may subscribe to ``manami/**`` and ask any service for its status;
a robot may ask only its own participant for a response. Anything else is denied.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

from protocol import keys
from protocol.services import SERVICES, TOOLS, foreign_keys, own_prefixes
from protocol.messages import is_robot_id
from services.certs.identities import ROUTER_COMMON_NAME

#: the robot ids the bus accepts (protocol.messages.RobotId): a name outside them is no robot's
#: what a member may send on the keys it owns: messages, liveliness tokens, answers to gets
_PUBLISH = ["put", "delete", "liveliness_token", "declare_queryable", "reply"]
#: the robot's services that publish, each under its own prefix (the service table's, protocol/services.py).
#: What the web service puts outside its prefix (the console's ``control/command``, the ``avatar/alive``
#: token) is not granted, as before the table: deriving it too would add both to each robot's rule (its
#: console could then stop its own session, which these rules refuse), a change left to issue 21.
ROBOT_PUBLISHERS: tuple[str, ...] = own_prefixes("robot", SERVICES)
#: what only learner hosts publish under each robot's prefix: the learner's own prefix, and the keys
#: of the operator's tools, which run on the PC with its identity (``control/`` of Foxglove's calls)
LEARNER_PREFIXES: tuple[str, ...] = tuple(
    dict.fromkeys(
        [
            *own_prefixes("learner", SERVICES),
            *(f.key.split("/")[0] for tool in TOOLS for f in foreign_keys(tool) if not f.wildcard),
        ]
    )
)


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


def fleet_access_control(robots: Sequence[str], learners: Sequence[str]) -> dict[str, Any]:
    """The ``access_control`` section for a router of the fleet ``robots`` served by ``learners``."""
    check_names(robots, learners)
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    for robot in robots:
        rules.append(
            {
                "id": f"robot-{robot}-publishes",
                "permission": "allow",
                "flows": ["ingress"],
                "messages": _PUBLISH,
                "key_exprs": [f"{keys.ROOT}/{robot}/{publisher}/**" for publisher in ROBOT_PUBLISHERS],
            }
        )
        rules.append(
            {
                # a simulated sensor that missed a pushed response asks its own participant for it
                "id": f"robot-{robot}-asks-participant",
                "permission": "allow",
                "flows": ["ingress"],
                "messages": ["query"],
                "key_exprs": [keys.response(robot)],
            }
        )
        subjects.append({"id": f"robot-{robot}", "cert_common_names": [robot]})
        policies.append(
            {
                "id": f"robot-{robot}",
                "rules": [f"robot-{robot}-publishes", f"robot-{robot}-asks-participant"],
                "subjects": [f"robot-{robot}"],
            }
        )
    learner_subjects = [f"learner-{name}" for name in learners]
    for name in learners:
        subjects.append({"id": f"learner-{name}", "cert_common_names": [name]})
    subjects.append({"id": "routers", "cert_common_names": [ROUTER_COMMON_NAME]})
    rules += [
        {
            "id": "learners-publish",
            "permission": "allow",
            "flows": ["ingress"],
            "messages": _PUBLISH,
            "key_exprs": [f"{keys.ROOT}/*/{prefix}/**" for prefix in LEARNER_PREFIXES],
        },
        {
            "id": "routers-relay",
            "permission": "allow",
            "flows": ["ingress"],
            "messages": [*_PUBLISH, "query"],
            "key_exprs": [f"{keys.ROOT}/**"],
        },
        {
            "id": "members-subscribe",
            "permission": "allow",
            "flows": ["ingress"],
            "messages": ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
            "key_exprs": [f"{keys.ROOT}/**"],
        },
        {
            "id": "members-ask-status",
            "permission": "allow",
            "flows": ["ingress"],
            "messages": ["query"],
            "key_exprs": [f"{keys.ROOT}/*/*/status"],
        },
        {
            # declare_subscriber egress tells a member's declared publisher that someone listens: without
            # it a zenoh 1.10 publisher sends its first put and then drops the rest at the source
            "id": "members-receive",
            "permission": "allow",
            "flows": ["egress"],
            "messages": ["put", "delete", "liveliness_token", "declare_subscriber", "query", "reply"],
            "key_exprs": [f"{keys.ROOT}/**"],
        },
    ]
    members = [*(f"robot-{robot}" for robot in robots), *learner_subjects, "routers"]
    policies += [
        {"id": "learners", "rules": ["learners-publish"], "subjects": learner_subjects},
        {"id": "routers", "rules": ["routers-relay"], "subjects": ["routers"]},
        {"id": "members", "rules": ["members-subscribe", "members-ask-status", "members-receive"], "subjects": members},
    ]
    if not learner_subjects:
        policies = [p for p in policies if p["id"] != "learners"]
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def router_config_text(robots: Sequence[str], learners: Sequence[str]) -> str:
    """A zenoh config file holding the fleet's ACL (``router.access_control`` names it)."""
    acl = json.dumps(fleet_access_control(robots, learners), indent=2)
    return (
        f"// The fleet's router access control, generated by `manami certs --robots {','.join(robots)}"
        f" --learners {','.join(learners)}`.\n"
        "// Run the router with it: manami run router --set router.access_control=THIS_FILE --set bus.tls.dir=DIR/router\n"
        f'{{\n  mode: "router",\n  access_control: {acl},\n}}\n'
    )
