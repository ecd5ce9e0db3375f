"""The paper's protocol (section 2.2.2) for one participant: parts A and B, counterbalanced, a pause between.

Layout of a study folder (default ``data/study``)::

    data/study/
      questionnaire.csv          every participant's answers (see questionnaire.py)
      P03/
        session.json             order, seeds, runner, and each part's status, times and step count
        A-frac/steps-frac.jsonl  part A's data (FRAC-Q-learning); nothing else writes here
        B-q/steps-q.jsonl        part B's data (traditional Q-learning)

Parts A and B take any two registered algorithms (``algorithms``; default frac and q, the paper's
design); a participant's session.json keeps theirs, and a rerun asking for others is refused.

Counterbalancing: the participant number (the digits at the end of the id, P03 -> 3) decides: odd
numbers meet A first (order AB), even numbers B first (BA), so consecutive participants alternate
and any even-sized group is balanced. ``order`` overrides it (an id without a number needs it).

A part that is done is never run again: re-running the command resumes with the part still to do.
A part folder that already holds data but is not recorded as done (an interrupted part) is refused
unless ``redo`` names it; its folder is then moved aside (``A-frac.interrupted-<time>``), not deleted.
"""

from __future__ import annotations

import os
import re
import tempfile
import time
import zlib
from collections.abc import Callable
from pathlib import Path

import msgspec

from services.experiments.questionnaire import PARTS, check_participant
from services.experiments.runners import PartRunner
from services.learner.registry import check_algorithm

SESSION_FILE = "session.json"
ORDERS = ("AB", "BA")


class StudyError(ValueError):
    """A protocol step that cannot go ahead; the message says what and what to do."""


class PartRecord(msgspec.Struct, kw_only=True):
    part: str
    algorithm: str
    folder: str
    seed: int
    status: str = "pending"  # pending, running, done, failed
    started: float | None = None
    finished: float | None = None
    steps: int = 0
    detail: str = ""


class SessionRecord(msgspec.Struct, kw_only=True):
    participant: str
    order: str
    runner: str
    duration_seconds: float
    pause_seconds: float
    parts: list[PartRecord]

    def part(self, name: str) -> PartRecord:
        return next(p for p in self.parts if p.part == name)

    @property
    def algorithms(self) -> dict[str, str]:
        """Part -> algorithm, A first."""
        return {p.part: p.algorithm for p in sorted(self.parts, key=lambda p: p.part)}

    @property
    def complete(self) -> bool:
        return all(p.status == "done" for p in self.parts)


def participant_number(participant: str) -> int | None:
    match = re.search(r"(\d+)$", participant)
    return int(match.group(1)) if match else None


def order_for(participant: str, order: str | None = None) -> str:
    """The counterbalanced order: odd participant numbers AB, even BA (module docstring)."""
    if order is not None:
        order = order.upper()
        if order not in ORDERS:
            raise StudyError(f"order {order!r} is not one of {ORDERS}")
        return order
    number = participant_number(participant)
    if number is None:
        raise StudyError(f"participant id {participant!r} ends in no number to counterbalance by; pass --order AB or BA")
    return "AB" if number % 2 == 1 else "BA"


def participant_seed(participant: str) -> int:
    """A stable seed from the id (the learners' seeds and a simulated participant derive from it)."""
    return zlib.crc32(participant.encode()) % 1_000_000


def part_folder(study: Path, participant: str, part: str, algorithm: str | None = None) -> Path:
    return study / participant / f"{part}-{algorithm or PARTS[part]}"


def check_algorithms(algorithms: tuple[str, ...]) -> dict[str, str]:
    """Part -> algorithm for parts A and B: two different registered algorithms."""
    if len(algorithms) != len(PARTS) or len(set(algorithms)) != len(algorithms):
        raise StudyError(f"algorithms {list(algorithms)}: parts A and B need two different algorithms")
    try:
        return {part: check_algorithm(name) for part, name in zip(PARTS, algorithms)}
    except ValueError as exc:
        raise StudyError(str(exc)) from None


def load_session(study: str | os.PathLike[str], participant: str) -> SessionRecord | None:
    file = Path(study) / participant / SESSION_FILE
    if not file.exists():
        return None
    try:
        return msgspec.json.decode(file.read_bytes(), type=SessionRecord)
    except msgspec.DecodeError as exc:
        raise StudyError(f"{file}: not a session record ({exc}); move it aside to start this participant again") from None


def save_session(study: Path, record: SessionRecord) -> None:
    folder = study / record.participant
    folder.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=folder, prefix=f".{SESSION_FILE}.", suffix=".tmp")
    try:
        with os.fdopen(handle, "wb") as out:
            out.write(msgspec.json.format(msgspec.json.encode(record), indent=2) + b"\n")
            out.flush()
            os.fsync(out.fileno())
        os.replace(temporary, folder / SESSION_FILE)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def new_session(participant: str, order: str, runner: str, duration: float, pause: float,
                algorithms: tuple[str, ...] = tuple(PARTS.values())) -> SessionRecord:
    seed = participant_seed(participant)
    named = check_algorithms(algorithms)
    parts = [
        PartRecord(part=part, algorithm=named[part], folder=f"{part}-{named[part]}", seed=seed * 2 + index)
        for index, part in enumerate(order)
    ]
    return SessionRecord(participant=participant, order=order, runner=runner, duration_seconds=duration,
                         pause_seconds=pause, parts=parts)


def countdown(seconds: float, say: Callable[[str], None], sleep: Callable[[float], None] = time.sleep) -> None:
    """The pause between parts, announced once a minute (Ctrl-C ends the whole command)."""
    remaining = seconds
    while remaining > 0:
        say(f"pause: {remaining:g} s left before the next part")
        step = min(60.0, remaining)
        sleep(step)
        remaining -= step


def run_participant(
    study: str | os.PathLike[str],
    participant: str,
    runner: PartRunner,
    duration_seconds: float = 600.0,
    pause_seconds: float = 120.0,
    order: str | None = None,
    redo: str | None = None,
    say: Callable[[str], None] = print,
    pause: Callable[[float, Callable[[str], None]], None] = countdown,
    algorithms: tuple[str, ...] | None = None,
) -> SessionRecord:
    """Run the parts of ``participant`` still to do, in their order, and record each in session.json.

    ``algorithms``: part A's and part B's (default: the session's, or frac and q for a new one)."""
    check_participant(participant)
    if duration_seconds <= 0 or pause_seconds < 0:
        raise StudyError(f"duration ({duration_seconds:g} s) must be > 0 and pause ({pause_seconds:g} s) >= 0")
    folder = Path(study)
    record = load_session(folder, participant)
    wanted = order_for(participant, order)
    if record is None:
        record = new_session(participant, wanted, runner.name, duration_seconds, pause_seconds,
                             algorithms or tuple(PARTS.values()))
    elif algorithms is not None and tuple(record.algorithms.values()) != tuple(algorithms):
        raise StudyError(f"{participant} already runs parts A, B with {', '.join(record.algorithms.values())} "
                         f"(session.json); not {', '.join(algorithms)}")
    elif order is not None and record.order != wanted:
        raise StudyError(f"{participant} already runs in order {record.order} (session.json); not {wanted}")
    if redo is not None:
        redo = redo.upper()
        if redo not in PARTS:
            raise StudyError(f"redo {redo!r} is not one of {sorted(PARTS)}")
        if record.part(redo).status == "done":
            raise StudyError(f"{participant} part {redo} is done; its data stays (move the folder aside by hand to redo it)")
    save_session(folder, record)
    ran_one = False
    for part in record.parts:
        if part.status == "done":
            say(f"{participant} part {part.part} ({part.algorithm}) is done already ({part.steps} steps)")
            continue
        data = folder / participant / part.folder
        if data.exists() and any(data.iterdir()):
            if redo != part.part:
                raise StudyError(
                    f"{data} already holds data from an unfinished part {part.part} ({part.status}); "
                    f"pass --redo {part.part} to move it aside and run the part again"
                )
            aside = data.with_name(f"{data.name}.interrupted-{time.strftime('%Y%m%dT%H%M%S')}")
            data.rename(aside)
            say(f"moved the unfinished part's data to {aside}")
        if ran_one and record.pause_seconds > 0:
            pause(record.pause_seconds, say)
        say(f"{participant} part {part.part}: {part.algorithm}, {runner.describe(record.duration_seconds)}")
        part.status, part.started, part.detail = "running", time.time(), ""
        save_session(folder, record)
        try:
            result = runner.run(part.algorithm, data, record.duration_seconds, part.seed, say)
        except BaseException as exc:
            part.status, part.finished = "failed", time.time()
            part.detail = f"{type(exc).__name__}: {exc}"
            save_session(folder, record)
            raise
        part.status, part.finished, part.steps = "done", time.time(), result.steps
        save_session(folder, record)
        say(f"{participant} part {part.part} done: {result.steps} steps in {result.seconds:.1f} s")
        ran_one = True
    return record


def study_sessions(study: str | os.PathLike[str]) -> list[SessionRecord]:
    """Every participant's session record in a study folder, by participant id."""
    folder = Path(study)
    if not folder.is_dir():
        raise StudyError(f"{folder}: no such study folder")
    records = []
    for child in sorted(folder.iterdir()):
        if (child / SESSION_FILE).exists():
            record = load_session(folder, child.name)
            if record is not None:
                records.append(record)
    return records
