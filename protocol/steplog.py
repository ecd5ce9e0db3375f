"""The step log's format: where it is, how it is read, and the one line a step is shown as.

The log is append-only JSON lines, one ``StepRecord`` a step (``services/learner/steplog.py`` writes
it: ``StepLog``). Whoever reads it (the launcher's view, the studies, ``manami verify``) reads it
here: a line cut short by a crash or being written is never taken for a step.
"""

from __future__ import annotations

import io
import os
from collections.abc import Iterator
from pathlib import Path

import msgspec

from protocol.codec import decode_json
from protocol.errors import Permanent
from protocol.messages import StepRecord


class StepLogError(RuntimeError, Permanent):
    """A step log line that is not a step record; names the file and the line."""


def step_log_path(folder: str | os.PathLike[str], algorithm: str) -> Path:
    """The step log of a session of ``algorithm`` in ``folder`` (``learner.data``): ``steps-<algorithm>.jsonl``."""
    return Path(folder) / f"steps-{algorithm}.jsonl"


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


def describe_step(record: StepRecord, categories: tuple[str, ...]) -> str:
    """The one line a step that ``manami sim`` and ``manami up`` print."""

    def show(value: float | None, unit: str) -> str:
        return "--" if value is None else f"{value:g}{unit}"

    emotion = "--" if record.emotion is None else str(record.emotion)
    flags = (
        (" forgot" if record.forgot else "")
        + (f" degraded({','.join(record.degraded_sensors)})" if record.degraded else "")
        + (f" not-done({','.join(record.missing_actuators)})" if record.missing_actuators else "")
        + (f" not-sensed({','.join(record.not_sensed)})" if record.not_sensed else "")
        + "".join(f" marker({marker.note!r})" for marker in record.markers)
    )
    return (
        f"step {record.step:5d}  S={record.state} {categories[record.category]:>12}/{record.action:<24}"
        f" talk {show(record.talk_seconds, 's'):>4} dist {show(record.distance_cm, 'cm'):>7}"
        f" {emotion:<8} s={record.score:+g} S'={record.next_state} r={record.reward:+g}{flags}"
    )
