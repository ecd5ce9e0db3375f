"""Files and folders that only their owner can read: 0600 files, 0700 folders, whatever the umask.

Everything a session, a study, a recording or a report writes is about a person (a child, in a
study), so nothing of it may be readable by the other users of the machine. Every writer in
manami goes through these three:

- ``private_folder(path)``: the folder and any missing parents, made 0700. A folder that exists is
  left as it is (it may be the user's own, or ``/tmp``).
- ``open_private(path, mode)``: a file opened for writing (``"wb"``, ``"ab"``, ``"w"``, ``"a"``),
  made 0600 when it is created, and tightened to 0600 when it exists with wider bits.
- ``write_private(path, data)``: replaces ``path`` atomically (a reader sees the old file or the
  new one, never a part) with a 0600 file; ``durable`` fsyncs it before the rename.

The modes are set explicitly (``chmod``) after creation because ``mkdir`` and ``open`` pass theirs
through the umask.
"""

from __future__ import annotations

import os
import stat
import tempfile
from pathlib import Path
from typing import IO, Any, Literal

PRIVATE_FILE = 0o600
PRIVATE_FOLDER = 0o700

WriteMode = Literal["wb", "ab", "w", "a"]
_FLAGS = {
    "w": os.O_WRONLY | os.O_CREAT | os.O_TRUNC,
    "a": os.O_WRONLY | os.O_CREAT | os.O_APPEND,
}


def private_folder(path: str | os.PathLike[str]) -> Path:
    """``path`` as a folder, it and every missing parent made 0700; returns it as a Path."""
    folder = Path(path)
    missing: list[Path] = []
    here = folder
    while not os.path.lexists(here):
        missing.append(here)
        if here.parent == here:
            break
        here = here.parent
    for one in reversed(missing):
        try:
            one.mkdir(mode=PRIVATE_FOLDER)
        except FileExistsError:  # another process made it at the same moment
            continue
        os.chmod(one, PRIVATE_FOLDER)
    return folder


def _tighten(fd: int) -> None:
    """A regular file we own with bits beyond 0600 (written before, or by something else) becomes 0600."""
    info = os.fstat(fd)
    if stat.S_ISREG(info.st_mode) and stat.S_IMODE(info.st_mode) != PRIVATE_FILE and info.st_uid == os.geteuid():
        os.fchmod(fd, PRIVATE_FILE)


def open_private(path: str | os.PathLike[str], mode: WriteMode = "ab", encoding: str | None = None) -> IO[Any]:
    """Open ``path`` for writing as a 0600 file (its missing folders made 0700)."""
    if mode not in ("wb", "ab", "w", "a"):
        raise ValueError(f"open_private: mode {mode!r} is not one of wb, ab, w, a")
    flags = _FLAGS[mode[0]] | os.O_CLOEXEC
    try:
        fd = os.open(path, flags, PRIVATE_FILE)
    except FileNotFoundError:
        private_folder(Path(path).parent)
        fd = os.open(path, flags, PRIVATE_FILE)
    try:
        _tighten(fd)
        if "b" in mode:
            return os.fdopen(fd, mode)
        return os.fdopen(fd, mode, encoding=encoding or "utf-8")
    except BaseException:
        os.close(fd)
        raise


def temporary_prefix(path: Path) -> str:
    """The name ``write_private``'s temporary files for ``path`` start with (they end in ``.tmp``)."""
    return f".{path.name}."


def fsync_directory(directory: Path) -> None:
    descriptor = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(descriptor)
    finally:
        os.close(descriptor)


def write_private(
    path: str | os.PathLike[str],
    data: bytes | str,
    durable: bool = False,
    sync_directory: bool = True,
    mode: int = PRIVATE_FILE,
) -> Path:
    """Replace ``path`` with ``data`` (str: UTF-8) atomically, as a 0600 file; its missing folders 0700.

    ``durable``: the data is on disk before the rename; with ``sync_directory`` the rename too. ``mode``:
    another mode for a file that is public on purpose (a certificate), set before any byte is written."""
    file = Path(path)
    directory = file.parent
    payload = data.encode("utf-8") if isinstance(data, str) else data
    try:
        fd, tmp = tempfile.mkstemp(prefix=temporary_prefix(file), suffix=".tmp", dir=directory)
    except FileNotFoundError:
        private_folder(directory)
        fd, tmp = tempfile.mkstemp(prefix=temporary_prefix(file), suffix=".tmp", dir=directory)
    try:
        os.fchmod(fd, mode)  # mkstemp's 0600 passes through the umask
        with os.fdopen(fd, "wb") as handle:
            handle.write(payload)
            if durable:
                handle.flush()
                os.fsync(handle.fileno())
        os.replace(tmp, file)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    if durable and sync_directory:
        fsync_directory(directory)
    return file
