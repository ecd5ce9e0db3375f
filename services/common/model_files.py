"""Model files pinned by hash: every model a service loads is checked against its SHA-256 first.

A model comes from package data or from a file a pinned wheel installs (found through the installed
distribution, without importing the package). ``ModelFile.verified`` gives its path once its digest
matches; a file that is missing or whose digest differs is one ``ModelMissing`` line naming the model,
the path and what to do. ``describe`` is what ``manami report`` and a service's log say of it.
"""

from __future__ import annotations

import importlib.metadata
import importlib.resources
from dataclasses import dataclass
from pathlib import Path

from protocol.catalogue import sha256  # CPython's own, not OpenSSL's: the one place that picks it
from protocol.errors import Permanent

CHUNK = 1 << 20


class ModelMissing(RuntimeError, Permanent):
    """A model file that cannot be used (missing, or not the pinned one); the message says what to do."""


def file_sha256(path: Path) -> str:
    digest = sha256()
    with path.open("rb") as stream:
        while chunk := stream.read(CHUNK):
            digest.update(chunk)
    hexdigest: str = digest.hexdigest()
    return hexdigest


@dataclass(frozen=True)
class ModelFile:
    """One model file: what it is, where it is found, and the SHA-256 it must have.

    ``package`` and ``member``: either a package whose data holds the file (``importlib.resources``)
    or, with ``distribution=True``, an installed distribution whose wheel ships it at ``member``
    (``importlib.metadata``: the package is never imported). ``install``: how to get it, for the error.
    A file with no place in a package (DeepFace's weights, in DeepFace's home) has ``package=""`` and
    is always checked at a path given to ``verified``.
    """

    name: str
    package: str
    member: str
    sha256: str
    install: str
    distribution: bool = False

    def path(self) -> Path | None:
        """Where the file is, or ``None`` when its package is not installed (or it has none)."""
        if not self.package:
            return None
        try:
            if self.distribution:
                return Path(str(importlib.metadata.distribution(self.package).locate_file(self.member)))
            return Path(str(importlib.resources.files(self.package).joinpath(self.member)))
        except (importlib.metadata.PackageNotFoundError, ModuleNotFoundError):
            return None

    def verified(self, path: Path | None = None) -> Path:
        """``path`` (default: where it is found) once its SHA-256 is the pinned one; ``ModelMissing`` else."""
        where = path if path is not None else self.path()
        if where is None or not where.is_file():
            if where is not None:
                at = f" at {where}"
            else:
                at = f" ({self.package} is not installed)" if self.package else " (no path was given)"
            raise ModelMissing(f"{self.name}: the model file is missing{at}; {self.install}")
        found = file_sha256(where)
        if found != self.sha256:
            raise ModelMissing(
                f"{self.name}: {where} is not the pinned model (SHA-256 {found[:16]}..., expected"
                f" {self.sha256[:16]}...); {self.install}"
            )
        return where

    def describe(self) -> str:
        """The model's name and the start of its pinned hash, as reports and logs give it."""
        return f"{self.name} (sha256 {self.sha256[:12]})"
