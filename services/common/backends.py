"""Back-ends chosen the way gpiozero chooses pin factories.

Each service has a registry ``{name: "module:Class"}``. The choice, in order: an explicit name
given by the caller (config or command line), then ``$MANAMI_<SERVICE>_BACKEND``, then the
service's default. A name may also be a ``module:Class`` path, for back-ends outside manami.
"""

from __future__ import annotations

import importlib
import os
from collections.abc import Mapping

from protocol.errors import Permanent


class BackendError(LookupError, Permanent):
    """A back-end that cannot be found or loaded; names the service and the choice."""


def backend_env_var(service: str) -> str:
    return f"MANAMI_{service.upper()}_BACKEND"


def chosen_backend_name(service: str, name: str | None, default: str) -> str:
    return name or os.environ.get(backend_env_var(service)) or default


def load_backend(service: str, name: str | None, registry: Mapping[str, str], default: str) -> type:
    """The back-end class for ``service``; raises ``BackendError`` naming what was asked for."""
    choice = chosen_backend_name(service, name, default)
    target = registry.get(choice, choice if ":" in choice else None)
    if target is None:
        raise BackendError(
            f"{service}: unknown back-end {choice!r}; expected one of {sorted(registry)} or 'module:Class'"
        )
    module_name, _, class_name = target.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise BackendError(f"{service}: back-end {choice!r} cannot be loaded: {exc}") from exc
    try:
        cls: type = getattr(module, class_name)
        return cls
    except AttributeError:
        raise BackendError(f"{service}: back-end {choice!r}: {module_name} has no {class_name}") from None
