"""How a robot's configuration is read: a TOML file decoded and validated with msgspec.

Every process reads it the same way (``load_config``): the defaults of its schema (services/config.py
composes the whole one, the same as deploy/manami.toml, where each field is documented), then the
file (``--config FILE`` or ``$MANAMI_CONFIG``), then environment overrides
``MANAMI__SECTION__FIELD=value`` (double underscores between the parts of a path:
``MANAMI__LEARNER__DEADLINES__TALK=5``), then command-line overrides (``--set
learner.deadlines.talk=5`` and each command's own flags). A value is read as a TOML value (``5``,
``true``, ``["tcp/127.0.0.1:7447"]``), or as a plain string when it is not one. A bad value stops the
start with an error that names the field.

Each package owns its settings (``services/learner/settings.py``, ``protocol/bus.py``'s
``BusSettings``...); this module knows none of them. A service is handed the whole configuration and
reads it through ``RobotConfig`` (what every service reads) and its own section.
"""

from __future__ import annotations

import argparse
import os
import re
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, TypeVar

import msgspec

from protocol.errors import Permanent

if TYPE_CHECKING:  # protocol.bus loads zenoh, which the pure settings modules that import this one need not
    from protocol.bus import BusSettings

CONFIG_ENV = "MANAMI_CONFIG"
ENV_PREFIX = "MANAMI__"

_Schema = TypeVar("_Schema", bound=msgspec.Struct)


class ConfigError(ValueError, Permanent):
    """A configuration that cannot be used; names the source and the field."""


class ServiceSettings(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    backend: str | None = None  # None: $MANAMI_<SERVICE>_BACKEND, else "simulated"
    options: dict[str, Any] = {}


class RobotConfig(Protocol):
    """What every service reads of the configuration; services/config.py's ``Config`` is one."""

    @property
    def robot(self) -> str: ...

    @property
    def robots(self) -> tuple[str, ...]: ...

    @property
    def catalogue(self) -> str | None: ...

    @property
    def bus(self) -> BusSettings: ...

    @property
    def served_robots(self) -> tuple[str, ...]: ...

    def service(self, name: str) -> ServiceSettings: ...


_Config = TypeVar("_Config", bound=RobotConfig)


def with_bus(config: _Config, bus: BusSettings) -> _Config:
    """``config`` with ``bus`` in place of its own."""
    # every RobotConfig is a msgspec Struct (services/config.py's Config, or a test's)
    replaced: _Config = msgspec.structs.replace(config, bus=bus)  # type: ignore[type-var]
    return replaced


def secret_variable(field: str) -> str:
    """The environment variable that sets ``field`` (``web.token`` -> ``MANAMI__WEB__TOKEN``)."""
    return ENV_PREFIX + "__".join(part.upper() for part in field.split("."))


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
    schema: type[_Schema],
    path: str | os.PathLike[str] | None = None,
    overrides: Mapping[str, Any] | None = None,
    environ: Mapping[str, str] | None = None,
) -> _Schema:
    """The configuration of ``schema``: defaults, file, environment, then ``overrides`` ({"a.b": value})."""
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
        return msgspec.convert(tree, schema)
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
