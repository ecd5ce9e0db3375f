"""One session per data folder: an exclusive OS lock on ``<folder>/session.lock``.

The process that writes a folder's step log holds ``fcntl.flock`` on the folder's lock file for the
life of its session (``SessionStore.open`` takes it, ``close`` lets it go), so a second session on
the folder is refused at once, with one line naming the first (its pid, command and start time,
which the file holds). The kernel drops the lock when its holder ends, however it ends: a crashed
session never blocks the next one, which takes the folder over and says whose lock it was.

``manami up`` takes its folder's lock before it starts anything (its service logs and summary go
there too) and hands it to its learner as an inherited file descriptor (``INHERITED_FD``): the
learner, and each restart of it, then holds the same lock rather than being refused by its own
launcher. Only a process that really holds that open file can pass that check.
"""

from __future__ import annotations

import fcntl
import json
import logging
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from protocol.errors import Permanent
from services.common.private_files import private_folder

log = logging.getLogger(__name__)

LOCK_FILE = "session.lock"
#: environment variable: the number of an inherited descriptor of a folder's locked lock file
INHERITED_FD = "MANAMI_FOLDER_LOCK_FD"


class FolderInUse(RuntimeError, Permanent):
    """Another session holds the folder; the message names the folder and that session."""


@dataclass(frozen=True)
class Holder:
    """Who holds (or last held) a folder: what its lock file says."""

    pid: int
    started: float
    command: str

    def describe(self) -> str:
        since = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(self.started))
        return f"pid {self.pid}, `{self.command}`, since {since}"


def this_command() -> str:
    """This process's command as a person types it (``manami up``, ``manami run learner``); never its
    arguments, which may hold a token."""
    script, words = Path(sys.argv[0]), sys.argv[1:]
    if script.name in ("manami", "cli.py") and words:
        return " ".join(["manami", *(words[:2] if words[0] == "run" else words[:1])])
    if script.name == "__main__.py":  # python -m services.learner
        return f"python -m services.{script.parent.name}"
    return script.name or "python"


def _read_holder(descriptor: int) -> Holder | None:
    raw = os.pread(descriptor, 4096, 0)
    if not raw.strip():
        return None
    try:
        fields = json.loads(raw)
        return Holder(pid=int(fields["pid"]), started=float(fields["started"]), command=str(fields["command"]))
    except (ValueError, KeyError, TypeError):
        return None


class FolderLock:
    """The exclusive lock on ``folder``'s session; ``acquire`` raises ``FolderInUse`` when taken."""

    def __init__(self, folder: str | os.PathLike[str], command: str | None = None) -> None:
        self.folder = Path(folder)
        self.path = self.folder / LOCK_FILE
        self.command = command or this_command()
        #: the holder whose lock was left behind (it ended without letting go) and taken over here
        self.took_over: Holder | None = None
        self._descriptor: int | None = None
        self._inherited = False

    @property
    def descriptor(self) -> int:
        if self._descriptor is None:
            raise RuntimeError(f"{self.path}: not held")
        return self._descriptor

    @property
    def held(self) -> bool:
        return self._descriptor is not None

    def acquire(self) -> FolderLock:
        if self._descriptor is not None:
            return self
        private_folder(self.folder)  # it and its missing parents 0700, whatever the umask
        inherited = self._inherited_descriptor()
        if inherited is not None:
            self._descriptor, self._inherited = inherited, True
            return self
        descriptor = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o600)
        try:
            fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _read_holder(descriptor)
            os.close(descriptor)
            who = holder.describe() if holder is not None else "it has not said who it is yet"
            raise FolderInUse(
                f"{self.folder} is in use by another session ({who}): one session per data folder;"
                " stop that one first, or choose another data folder"
            ) from None
        except BaseException:
            os.close(descriptor)
            raise
        previous = _read_holder(descriptor)
        if previous is not None:
            self.took_over = previous
            log.warning(
                "%s: took over the lock of a session that ended without letting it go (%s)",
                self.folder,
                previous.describe(),
            )
        me = json.dumps({"pid": os.getpid(), "started": time.time(), "command": self.command})
        os.ftruncate(descriptor, 0)
        os.pwrite(descriptor, (me + "\n").encode(), 0)
        self._descriptor = descriptor
        return self

    def _inherited_descriptor(self) -> int | None:
        """The descriptor a launcher passed down, when it is this folder's lock file, held."""
        value = os.environ.get(INHERITED_FD, "")
        if not value.isdigit():
            return None
        descriptor = int(value)
        try:
            mine, theirs = os.stat(self.path), os.fstat(descriptor)
        except OSError:
            return None
        if (mine.st_dev, mine.st_ino) != (theirs.st_dev, theirs.st_ino):
            return None  # another folder's (a learner host's robots are in subfolders of it)
        try:  # the launcher's open file holds the lock already, so this succeeds at once when it is that one
            fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            return None
        del os.environ[INHERITED_FD]  # taken once: once closed, its number may be another file's
        return descriptor

    def release(self) -> None:
        """Let the folder go. An inherited lock stays with the launcher that passed it on."""
        if self._descriptor is None:
            return
        descriptor, self._descriptor = self._descriptor, None
        if not self._inherited:
            os.ftruncate(descriptor, 0)  # a clean end names no holder: the next session takes over nothing
        os.close(descriptor)

    def drop(self) -> None:
        """Let go as a crash does: the file still names this holder (tests of what a crash leaves)."""
        if self._descriptor is not None:
            os.close(self._descriptor)
            self._descriptor = None

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()
