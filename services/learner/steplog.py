"""The step log: append-only JSON lines, one ``StepRecord`` a step, flushed every step.

A crash can leave a torn last line; opening the log cuts it off (and says so) instead of
parsing it as data, so every line in the file is a whole step.
"""

from __future__ import annotations

import logging
import io
import os
from collections.abc import Iterator
from pathlib import Path

import msgspec

from protocol.codec import decode_json, encode_json
from protocol.errors import Permanent
from protocol.messages import StepRecord
from services.common.private_files import fsync_directory, open_private, private_folder

log = logging.getLogger(__name__)


class StepLogError(RuntimeError, Permanent):
    """A step log line that is not a step record; names the file and the line."""


def repair_torn_tail(path: Path) -> int:
    """Cut a last line that has no newline (a write torn by a crash). Returns the bytes cut."""
    if not path.exists():
        return 0
    with path.open("rb+") as handle:
        size = handle.seek(0, os.SEEK_END)
        if size == 0:
            return 0
        # look back in growing blocks for the last newline
        block, end = 4096, size
        handle.seek(size - 1)
        if handle.read(1) == b"\n":
            return 0
        keep = 0
        while end > 0:
            start = max(0, end - block)
            handle.seek(start)
            chunk = handle.read(end - start)
            cut = chunk.rfind(b"\n")
            if cut >= 0:
                keep = start + cut + 1
                break
            end = start
        handle.truncate(keep)
        handle.flush()
        os.fsync(handle.fileno())
    log.warning("%s: cut a torn last line of %d bytes left by an interrupted write", path, size - keep)
    return size - keep


def last_logged_step(path: str | os.PathLike[str]) -> int:
    """The step of the last whole record in the log at ``path`` (0: none, or no log), without
    changing it: a torn last line, being written or left by a crash, is not counted."""
    file = Path(path)
    if not file.exists():
        return 0
    lines = file.read_bytes().split(b"\n")[:-1]  # what follows the last newline is not a whole line
    for line in reversed(lines):
        if line.strip():
            try:
                record: StepRecord = decode_json(line, StepRecord)
                return record.step
            except msgspec.DecodeError as exc:
                raise StepLogError(f"{file}: last line is not a step record: {exc}") from None
    return 0


def read_steps(path: str | os.PathLike[str], data: bytes | None = None) -> Iterator[StepRecord]:
    """Every record of a step log, in order; a bad line raises ``StepLogError``. ``data``: the log's
    content read already (an encrypted study's, unsealed), ``path`` only naming it."""
    file = Path(path)
    with file.open("rb") if data is None else io.BytesIO(data) as handle:
        for number, line in enumerate(handle, start=1):
            if not line.endswith(b"\n"):
                raise StepLogError(f"{file}:{number}: torn last line (no newline); open it with StepLog to repair")
            try:
                yield decode_json(line, StepRecord)
            except msgspec.DecodeError as exc:
                raise StepLogError(f"{file}:{number}: not a step record: {exc}") from None


class StepLog:
    """Appends step records to a JSON-lines file. ``durable`` adds an fsync per step."""

    def __init__(self, path: str | os.PathLike[str], durable: bool = False) -> None:
        self.path = Path(path)
        private_folder(self.path.parent)
        self.repaired_bytes = repair_torn_tail(self.path)
        self.durable = durable
        created = not self.path.exists()
        self._handle = open_private(self.path, "ab")
        if durable and created:  # the new name itself must survive a power cut, once
            fsync_directory(self.path.parent)

    def last_step(self) -> int:
        """The step number of the last record, 0 for an empty log."""
        last = 0
        for record in read_steps(self.path):
            last = record.step
        return last

    def append(self, record: StepRecord) -> None:
        self._handle.write(encode_json(record) + b"\n")
        self._handle.flush()
        if self.durable:
            os.fsync(self._handle.fileno())

    def close(self) -> None:
        self._handle.close()

    def __enter__(self) -> StepLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class StepTail:
    """The records appended to a step log since the last ``read``, whole lines only (another process
    writes it). A log that shrank (rewritten when a session was mended) is read again from its start."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self._offset = 0
        self._partial = b""

    def read(self) -> list[StepRecord]:
        try:
            with self.path.open("rb") as handle:
                if handle.seek(0, os.SEEK_END) < self._offset:
                    self._offset, self._partial = 0, b""
                handle.seek(self._offset)
                data = handle.read()
        except FileNotFoundError:
            return []
        self._offset += len(data)
        *lines, self._partial = (self._partial + data).split(b"\n")
        records: list[StepRecord] = []
        for line in lines:
            try:
                records.append(decode_json(line, StepRecord))
            except msgspec.DecodeError as exc:
                raise StepLogError(f"{self.path}: not a step record: {exc}") from None
        return records
