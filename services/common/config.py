"""The one configuration of a robot: a TOML file decoded and validated with msgspec.

Every service reads it the same way (``load_config``): the defaults below (the same as
deploy/manami.toml, where each field is documented), then the file (``--config FILE`` or
``$MANAMI_CONFIG``), then environment overrides ``MANAMI__SECTION__FIELD=value`` (double
underscores between the parts of a path: ``MANAMI__LEARNER__DEADLINES__TALK=5``), then command-line
overrides (``--set learner.deadlines.talk=5`` and each command's own flags). A value is read as a
TOML value (``5``, ``true``, ``["tcp/127.0.0.1:7447"]``), or as a plain string when it is not one.
A bad value stops the start with an error that names the field.

Each package owns its settings (``services/learner/settings.py``, ``services/participant/settings.py``,
``protocol/bus.py``'s ``BusSettings``); this module only composes them, so a sensor's or an
actuator's process loads no learner and no simulated participant.
"""

from __future__ import annotations

import argparse
import os
import sys
import re
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any

import msgspec

from protocol.bus import BusSettings
from protocol.messages import RobotId
from protocol.errors import Permanent
from protocol.services import SERVICE_NAMES, UP_SERVICES
from services.learner.settings import Deadlines, LearnerSettings
from services.participant.settings import ParticipantSettings
from services.web.settings import WebSettings

CONFIG_ENV = "MANAMI_CONFIG"
ENV_PREFIX = "MANAMI__"

_Seconds = Annotated[float, msgspec.Meta(ge=0)]
_Positive = Annotated[float, msgspec.Meta(gt=0)]


class ConfigError(ValueError, Permanent):
    """A configuration that cannot be used; names the source and the field."""


class ServiceSettings(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    backend: str | None = None  # None: $MANAMI_<SERVICE>_BACKEND, else "simulated"
    options: dict[str, Any] = {}


class MotionSettings(ServiceSettings, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """motion's safety (besides its back-end): the arms go to rest when the service stops, when the
    learner's liveliness token goes, and ``idle_rest`` seconds after the last action command."""

    idle_rest: _Seconds = 30.0  # 0: never for idleness


class RouterSettings(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    listen: tuple[str, ...] = ("tcp/127.0.0.1:7447",)
    access_control: str = ""  # "": made from the service table (services/certs/acl.py)
    connect: tuple[str, ...] = ()  # other routers to mesh with


class UpSettings(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    services: tuple[str, ...] = UP_SERVICES
    stop_timeout: _Positive = 5.0

    def __post_init__(self) -> None:
        unknown = [s for s in self.services if s not in SERVICE_NAMES]
        if unknown:
            raise ValueError(f"services: unknown services {unknown}; expected some of {list(SERVICE_NAMES)}")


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


def secret_variable(field: str) -> str:
    """The environment variable that sets ``field`` (``web.token`` -> ``MANAMI__WEB__TOKEN``)."""
    return ENV_PREFIX + "__".join(part.upper() for part in field.split("."))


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


def parse_value(text: str) -> Any:
    """A TOML value (``5``, ``true``, ``[1, 2]``, ``"x"``), or the text itself."""
    try:
        return tomllib.loads(f"value = {text}")["value"]
    except tomllib.TOMLDecodeError:
        return text


def _set_path(tree: dict[str, Any], path: str, value: Any, source: str) -> None:
    parts = [p for p in path.split(".") if p]
    if not parts:
        raise ConfigError(f"{source}: empty field name")
    node = tree
    for part in parts[:-1]:
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise ConfigError(f"{source}: {path}: {part} is not a table")
        node = child
    node[parts[-1]] = value


def env_overrides(environ: Mapping[str, str]) -> dict[str, str]:
    """``MANAMI__LEARNER__STEPS=5`` -> ``{"learner.steps": "5"}``."""
    return {
        name[len(ENV_PREFIX) :].lower().replace("__", "."): value
        for name, value in environ.items()
        if name.startswith(ENV_PREFIX) and len(name) > len(ENV_PREFIX)
    }


def load_config(
    path: str | os.PathLike[str] | None = None,
    overrides: Mapping[str, Any] | None = None,
    environ: Mapping[str, str] | None = None,
) -> Config:
    """The configuration: defaults, file, environment, then ``overrides`` ({"a.b": value})."""
    environ = os.environ if environ is None else environ
    file = path if path is not None else environ.get(CONFIG_ENV)
    tree: dict[str, Any] = {}
    if file:
        try:
            tree = tomllib.loads(Path(file).read_text(encoding="utf-8"))
        except OSError as exc:
            raise ConfigError(f"{file}: cannot read the configuration: {exc.strerror}") from None
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{file}: not valid TOML: {exc}") from None
    #: field -> where its value came from, so an error names the source that set the bad value
    origin: dict[str, str] = {}
    for name, text in env_overrides(environ).items():
        variable = f"${ENV_PREFIX}{name.upper().replace('.', '__')}"
        _set_path(tree, name, parse_value(text), variable)
        origin[name] = variable
    for name, value in (overrides or {}).items():
        _set_path(tree, name, value, f"override {name}")
        origin[name] = f"the command line ({name}={value!r})"
    try:
        return msgspec.convert(tree, Config)
    except msgspec.ValidationError as exc:
        message = str(exc)
        what, _, where = message.partition(" - at `")
        field = where.rstrip("`").removeprefix("$").removeprefix(".") or "top level"
        bad = _bad_field(field, what)
        # who set the bad field (or a table holding it); the fields inside the table only when the
        # message does not say which of them is bad
        setters = [label for name, label in origin.items() if name == bad or bad.startswith(f"{name}.")]
        if not setters and bad == field:
            setters = [label for name, label in origin.items() if name.startswith(f"{field}.")]
        source = setters[-1] if setters else str(file) if file else "the built-in defaults"
        raise ConfigError(f"{source}: {field}: {what}") from None


def _bad_field(field: str, what: str) -> str:
    """The field a validation error at ``field`` is about: an unknown field inside it, or the one its
    message names (a section's check names its field: "learner.algorithm 'fracq' is unknown")."""
    unknown = re.search(r"unknown field `([^`]+)`", what)
    if unknown:
        return unknown[1] if field == "top level" else f"{field}.{unknown[1]}"
    named = re.search(rf"(?<![\w.]){re.escape(field)}\.[\w.]*\w", what) if field != "top level" else None
    return named[0] if named else field


def add_config_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", metavar="FILE", help=f"configuration file (TOML; default ${CONFIG_ENV})")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override one field, e.g. --set learner.deadlines.talk=5 (repeatable)",
    )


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


__all__ = [
    "CONFIG_ENV",
    "ENV_PREFIX",
    "Config",
    "ConfigError",
    "Deadlines",
    "LearnerSettings",
    "MotionSettings",
    "ParticipantSettings",
    "RouterSettings",
    "ServiceSettings",
    "UpSettings",
    "add_config_arguments",
    "config_from_args",
    "env_overrides",
    "load_config",
    "overrides_from_args",
    "parse_value",
]
