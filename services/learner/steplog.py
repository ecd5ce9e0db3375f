"""Writing the step log: append-only JSON lines, one ``StepRecord`` a step, flushed every step.

A crash can leave a torn last line; opening the log cuts it off (and says so) instead of
parsing it as data, so every line in the file is a whole step. Its format, and reading it, are
``protocol/steplog.py``'s.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

from protocol.codec import encode_json
from protocol.messages import StepRecord
from protocol.steplog import read_steps
from services.common.private_files import fsync_directory, open_private, private_folder

log = logging.getLogger(__name__)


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
