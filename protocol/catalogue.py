"""The action catalogue: categories and actions, decoded and validated from a TOML file."""

from __future__ import annotations

import enum
import importlib.util
import os
import re
import tomllib
from pathlib import Path
from typing import Annotated

import msgspec

# CPython's own SHA-256: hashlib would map OpenSSL's libcrypto (3.4 MiB of RSS) into every service.
# The one place that picks it: services/common/model_files.py hashes model files with this one too.
try:
    from _sha256 import sha256 as sha256
except ImportError:  # another Python
    from hashlib import sha256 as sha256

from protocol.errors import Permanent

CATALOGUE_ENV = "MANAMI_CATALOGUE"
#: the package whose data the default catalogue is (deploy/catalogue.toml, pyproject.toml's package-data)
DATA_PACKAGE = "deploy"
_ID_PATTERN = r"^[a-z0-9_]{1,64}(?!\n)$"  # (?!\n): Python's $ alone matches before a final newline


class Motion(enum.StrEnum):
    """Arm motions the motion service knows. ``rest`` keeps both arms down."""

    REST = "rest"
    WAVE_RIGHT = "wave_right"
    WAVE_LEFT = "wave_left"
    WAVE_BOTH = "wave_both"
    RAISE_RIGHT = "raise_right"
    RAISE_LEFT = "raise_left"
    RAISE_BOTH = "raise_both"
    FLAP = "flap"
    NOD = "nod"


class CatalogueError(ValueError, Permanent):
    """A catalogue file that cannot be used; the message names the file, the entry and the fault."""


class Action(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    id: Annotated[str, msgspec.Meta(pattern=_ID_PATTERN)]
    category: Annotated[str, msgspec.Meta(min_length=1)]
    words: Annotated[str, msgspec.Meta(min_length=1)]
    motion: Motion


class _CatalogueFile(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    version: int
    categories: Annotated[list[Annotated[str, msgspec.Meta(min_length=1)]], msgspec.Meta(min_length=1)]
    actions: Annotated[list[Action], msgspec.Meta(min_length=1)]


class Catalogue:
    """Validated catalogue with the index lookups the learner needs."""

    __slots__ = ("source", "categories", "actions", "category_of", "actions_in", "index_of", "_digest")

    def __init__(self, categories: list[str], actions: list[Action], source: str = "<memory>") -> None:
        self.source = source
        self.categories: tuple[str, ...] = tuple(categories)
        self.actions: tuple[Action, ...] = tuple(actions)
        position = {name: i for i, name in enumerate(self.categories)}
        #: category index of each action, by action index
        self.category_of: tuple[int, ...] = tuple(position[a.category] for a in self.actions)
        #: action indices of each category, by category index
        self.actions_in: tuple[tuple[int, ...], ...] = tuple(
            tuple(i for i, c in enumerate(self.category_of) if c == k) for k in range(len(self.categories))
        )
        self.index_of: dict[str, int] = {a.id: i for i, a in enumerate(self.actions)}
        self._digest = ""

    @property
    def n_categories(self) -> int:
        return len(self.categories)

    @property
    def n_actions(self) -> int:
        return len(self.actions)

    def action(self, action_id: str) -> Action:
        return self.actions[self.index_of[action_id]]

    def digest(self) -> str:
        """A short fingerprint of what the learner depends on (ids and categories, in order)."""
        if not self._digest:
            text = "|".join(self.categories) + "#" + "|".join(f"{a.id}:{a.category}" for a in self.actions)
            self._digest = sha256(text.encode()).hexdigest()[:16]
        return self._digest


def default_catalogue_path() -> Path:
    """``$MANAMI_CATALOGUE`` if set, else the packaged ``deploy/catalogue.toml``."""
    env = os.environ.get(CATALOGUE_ENV)
    if env:
        return Path(env)
    # deploy (manami's data package, installed beside protocol) is found, not imported: the contract
    # runs none of its code (lint-imports forbids protocol -> deploy)
    spec = importlib.util.find_spec(DATA_PACKAGE)
    folders = spec.submodule_search_locations if spec is not None else None
    if not folders:
        raise CatalogueError(f"manami's data package {DATA_PACKAGE!r} is not installed: no default catalogue")
    return Path(next(iter(folders))) / "catalogue.toml"


def _entry_name(raw: object, where: str) -> str:
    """Turn msgspec's ``$.actions[3].motion`` into ``actions[3] (id 'x')``."""
    match = re.match(r"\$\.actions\[(\d+)\]", where)
    if not match:
        return where.removeprefix("$.") or "top level"
    index = int(match.group(1))
    entry = f"actions[{index}]"
    ident: object = None
    actions = raw.get("actions") if isinstance(raw, dict) else None
    if isinstance(actions, list) and 0 <= index < len(actions) and isinstance(actions[index], dict):
        ident = actions[index].get("id")
    return f"{entry} (id {ident!r})" if isinstance(ident, str) else entry


def parse_catalogue(text: str, source: str = "<memory>") -> Catalogue:
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CatalogueError(f"{source}: not valid TOML: {exc}") from None
    try:
        data = msgspec.convert(raw, _CatalogueFile)
    except msgspec.ValidationError as exc:
        message = str(exc)
        where = message.rsplit(" - at `", 1)[1].rstrip("`") if " - at `" in message else "$"
        what = message.split(" - at `", 1)[0]
        raise CatalogueError(f"{source}: {_entry_name(raw, where)}: {what} (at {where})") from None
    if data.version != 1:
        raise CatalogueError(f"{source}: version: {data.version} is not supported (expected 1)")
    if len(set(data.categories)) != len(data.categories):
        raise CatalogueError(f"{source}: categories: names repeat: {data.categories}")
    seen: dict[str, int] = {}
    for i, action in enumerate(data.actions):
        entry = f"actions[{i}] (id {action.id!r})"
        if action.id in seen:
            raise CatalogueError(f"{source}: {entry}: id repeats actions[{seen[action.id]}]")
        seen[action.id] = i
        if action.category not in data.categories:
            raise CatalogueError(f"{source}: {entry}: category {action.category!r} is not one of {data.categories}")
    for name in data.categories:
        if not any(a.category == name for a in data.actions):
            raise CatalogueError(f"{source}: categories: {name!r} has no actions")
    return Catalogue(list(data.categories), list(data.actions), source=source)


def load_catalogue(path: str | os.PathLike[str] | None = None) -> Catalogue:
    """Load and validate a catalogue file; ``None`` loads the default one."""
    file = Path(path) if path is not None else default_catalogue_path()
    try:
        text = file.read_text(encoding="utf-8")
    except OSError as exc:
        raise CatalogueError(f"{file}: cannot read the catalogue: {exc.strerror}") from None
    return parse_catalogue(text, source=str(file))


def voice_file(voices_dir: str | os.PathLike[str], action: Action) -> Path:
    """Where the voice says ``action``: ``<voices>/<action id>.wav`` (the voice service and the avatar page alike)."""
    return Path(voices_dir) / f"{action.id}.wav"
