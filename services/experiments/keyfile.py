"""The experimenter's key file: what ties a study's pseudonyms to the children, kept outside the study.

A study folder names nobody (``P-7KQ3``); the experimenter still needs to know who P-7KQ3 is (to
answer a parent, to erase on request). That goes in a key file the experimenter names
(``--key-file ~/study-keys.json``): a JSON object, 0600, that manami refuses to place inside the
study folder (a study folder can then be shown, copied or archived without it)::

    {
      "about": "manami key file: ...",
      "study": "/home/me/data/study",
      "participants": {
        "P-7KQ3": {"note": "Aiko T., class 2", "added": "2026-12-20T23:10:00Z"}
      }
    }

One key file is one study's (``study``: the study folder's absolute path when the file was made);
another study's is refused, so erasing ``S07`` of one study never takes the note of another's ``S07``.
An entry is an object: manami writes ``note`` and ``added``; anything else the experimenter adds to
it by hand is kept as it is, and is exported and erased with it.

Writing never loses what was saved: the file is read whole first (one that does not read as a key
file is refused, never overwritten), changed under a lock on its folder (two commands at once
cannot drop each other's entry), and replaced atomically and durably as a 0600 file
(``services/common/private_files.write_private``). A symlink is followed: its target is written.
"""

from __future__ import annotations

import contextlib
import datetime
import fcntl
import json
import os
import stat
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from services.common.private_files import PRIVATE_FILE, write_private

ABOUT = (
    "manami key file: the study's pseudonyms and what the experimenter keeps of each child; "
    "keep it outside the study folder, readable by you alone (0600)"
)


class KeyFileError(ValueError):
    """A key file that cannot be used as asked; the message names it and what is wrong."""


def key_file_path(path: str | os.PathLike[str], study: str | os.PathLike[str]) -> Path:
    """``path`` made absolute (a symlink followed), refused when it lies in the study folder ``study``."""
    target = Path(path).expanduser().resolve()
    folder = Path(study).expanduser().resolve()
    if target == folder or target.is_relative_to(folder):
        raise KeyFileError(
            f"key file {path} is inside the study folder {study}: keep it outside "
            "(the study folder names nobody and can be shown as it is)"
        )
    if target.is_dir():
        raise KeyFileError(f"key file {path} is a folder; name a file, e.g. ~/study-keys.json")
    if not target.parent.is_dir():
        raise KeyFileError(f"key file {path}: its folder {target.parent} does not exist")
    return target


def _read(path: Path, study: Path) -> dict[str, Any]:
    """The key file's content (a new one when it does not exist), checked to be ``study``'s."""
    if not path.exists():
        return {"about": ABOUT, "study": str(study), "participants": {}}
    try:
        content = json.loads(path.read_bytes())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise KeyFileError(f"key file {path} is not JSON ({exc}); it was left as it is") from None
    if (
        not isinstance(content, dict)
        or not isinstance(content.get("study"), str)
        or not isinstance(content.get("participants"), dict)
        or not all(isinstance(entry, dict) for entry in content["participants"].values())
    ):
        raise KeyFileError(
            f'key file {path} is not a manami key file (an object with "study" and "participants", '
            "each participant's entry an object); it was left as it is"
        )
    if Path(content["study"]) != study:
        raise KeyFileError(
            f"key file {path} is the key file of the study {content['study']}, not of {study}: give each "
            'study its own key file (a study moved? change the file\'s "study" to its new folder)'
        )
    return content


def _tighten(path: Path) -> str | None:
    """A key file we own that others may read is made 0600; what its mode was, else None."""
    if not path.exists():
        return None
    info = path.stat()
    mode = stat.S_IMODE(info.st_mode)
    if mode == PRIVATE_FILE or info.st_uid != os.geteuid():
        return None
    path.chmod(PRIVATE_FILE)
    return f"{mode:04o}"


@contextlib.contextmanager
def _locked(path: Path) -> Iterator[None]:
    """An exclusive lock on the key file's folder for a read-change-write (the file itself is replaced
    by a rename, so a lock on it would not hold across writers)."""
    descriptor = os.open(path.parent, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    try:
        fcntl.flock(descriptor, fcntl.LOCK_EX)
        yield
    finally:
        os.close(descriptor)


def _write(path: Path, content: dict[str, Any]) -> None:
    text = json.dumps(content, indent=2, ensure_ascii=False) + "\n"
    write_private(path, text, durable=True)


def _now() -> str:
    return datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds").replace("+00:00", "Z")


class KeyFile:
    """One study's key file at ``path`` (``key_file_path`` checks where it is)."""

    def __init__(self, path: str | os.PathLike[str], study: str | os.PathLike[str]) -> None:
        self.path = key_file_path(path, study)
        self.study = Path(study).expanduser().resolve()
        #: the mode a key file readable by others had before it was made 0600 (None: it was private)
        self.was_open: str | None = None

    def check(self) -> dict[str, Any]:
        """The file's content as it is now; KeyFileError when it is not this study's key file."""
        self.was_open = _tighten(self.path) or self.was_open
        return _read(self.path, self.study)

    def entry(self, participant: str) -> dict[str, Any] | None:
        """What the key file holds of ``participant``, None when nothing."""
        entry: dict[str, Any] | None = self.check()["participants"].get(participant)
        return entry

    def set_note(self, participant: str, note: str, replace: bool = False) -> dict[str, Any]:
        """Write ``note`` as ``participant``'s; a note they have already is replaced only with ``replace``
        (KeyFileError otherwise, and nothing changes). The rest of their entry, and every other, is kept."""
        if not note.strip():
            raise KeyFileError("--note is empty: say what to keep of the participant (or leave out --key-file)")
        with _locked(self.path):
            content = self.check()
            entry = dict(content["participants"].get(participant, {}))
            if "note" in entry and not replace:
                raise KeyFileError(
                    f"key file {self.path} has a note of {participant} already; pass --replace to replace it "
                    "(nothing was changed)"
                )
            entry.setdefault("added", _now())
            entry["note"] = note
            content["participants"][participant] = entry
            _write(self.path, content)
        return entry

    def remove(self, participants: list[str]) -> int:
        """Remove the entries of ``participants``; how many it held. The file is rewritten only when
        it held one; the others' entries are kept as they were."""
        with _locked(self.path):
            content = self.check()
            held = [p for p in participants if p in content["participants"]]
            for participant in held:
                del content["participants"][participant]
            if held:
                _write(self.path, content)
        return len(held)
