"""The one configuration of a robot, whole: every package's settings composed into ``Config``.

Only the entry points import this module (``manami`` and its commands, ``manami run``, ``manami up``,
the tools): a service is handed the ``Config`` they load and reads it through what it needs of it
(services/common/config.py's ``RobotConfig`` and its own section), so a sensor's or an actuator's code
imports no other service's settings. How it is read (defaults, file, environment, ``--set``) is
services/common/config.py's ``load_config``; each field is documented in deploy/manami.toml.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Mapping
from typing import Any

import msgspec

from protocol.bus import BusSettings
from protocol.messages import RobotId
from services.common import config as loader
from services.common.config import ConfigError, ServiceSettings, parse_value, secret_variable
from services.learner.settings import LearnerSettings
from services.motion.settings import MotionSettings
from services.participant.settings import ParticipantSettings
from services.router.settings import RouterSettings
from services.up.settings import UpSettings
from services.web.settings import WebSettings


class Config(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    robot: RobotId = "manami"
    robots: tuple[RobotId, ...] = ()  # a fleet served from one process; empty: just ``robot``
    catalogue: str | None = None
    bus: BusSettings = BusSettings()
    router: RouterSettings = RouterSettings()
    up: UpSettings = UpSettings()
    learner: LearnerSettings = LearnerSettings()
    participant: ParticipantSettings = ParticipantSettings()
    audio: ServiceSettings = ServiceSettings()
    range: ServiceSettings = ServiceSettings()
    vision: ServiceSettings = ServiceSettings()
    motion: MotionSettings = MotionSettings()
    voice: ServiceSettings = ServiceSettings()
    web: WebSettings = WebSettings()

    def service(self, name: str) -> ServiceSettings:
        """A service's section; a service of the table with no section of its own gets the defaults."""
        section = getattr(self, name, None)
        return section if isinstance(section, ServiceSettings) else ServiceSettings()

    @property
    def served_robots(self) -> tuple[str, ...]:
        """The robots this process serves: ``robots``, else ``robot`` alone."""
        return self.robots or (self.robot,)


#: the config fields that hold secrets: never on a command line (``ps`` shows every process's to every
#: user), in a log or in a report. ``manami up`` passes them to the one service of their section
#: through its environment (``secret_variable``); reports show them ``redacted``.
SECRET_FIELDS: tuple[str, ...] = ("web.token", "web.avatar_token")
REDACTED = "(redacted)"


def redacted(config: Config) -> dict[str, Any]:
    """``config`` as plain data, each secret field that is set shown as ``REDACTED``."""
    tree: dict[str, Any] = msgspec.to_builtins(config)
    for field in SECRET_FIELDS:
        *sections, name = field.split(".")
        node = tree
        for section in sections:
            node = node[section]
        if node.get(name):
            node[name] = REDACTED
    return tree


def load_config(
    path: str | os.PathLike[str] | None = None,
    overrides: Mapping[str, Any] | None = None,
    environ: Mapping[str, str] | None = None,
) -> Config:
    """The configuration: defaults, file, environment, then ``overrides`` ({"a.b": value})."""
    return loader.load_config(Config, path, overrides, environ)


def overrides_from_args(args: argparse.Namespace) -> dict[str, Any]:
    pairs: dict[str, Any] = {}
    for item in getattr(args, "set", []) or []:
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise ConfigError(f"--set {item!r}: expected FIELD=VALUE")
        pairs[name.strip()] = parse_value(value)
        if name.strip() in SECRET_FIELDS:
            print(
                f"manami: warning: --set {name.strip()} puts a secret on this command line, which ps shows to every"
                f" user of this machine; set it in a config file only you can read (0600) or in"
                f" ${secret_variable(name.strip())}",
                file=sys.stderr,
                flush=True,
            )
    return pairs


def config_from_args(args: argparse.Namespace, extra: Mapping[str, Any] | None = None) -> Config:
    """The configuration a command runs with: its ``--config``, ``--set`` pairs, then ``extra``."""
    overrides = overrides_from_args(args)
    overrides.update({k: v for k, v in (extra or {}).items() if v is not None})
    return load_config(getattr(args, "config", None), overrides)
