"""The paper's protocol (section 2.2.2) for one participant: parts A and B, counterbalanced, a pause between.

Layout of a study folder (default ``data/study``)::

    data/study/
      study.json                 the study's design, if set up with `manami experiment init` (encrypted or not)
      questionnaire.csv          every participant's answers (see questionnaire.py; an encrypted study's
                                 are each participant's own P03/answers.csv, sealed: encryption.py)
      P03/
        participant.json         added by `manami participants add`: order, pseudonym or not, consent scopes
        session.json             order, seeds, runner, and each part's status, times and step count
        A-frac/steps-frac.jsonl  part A's data (FRAC-Q-learning); nothing else writes here
        B-q/steps-q.jsonl        part B's data (traditional Q-learning)
      recordings/P03.mcap        what `manami record` recorded meanwhile, if you put it here
      erasures.jsonl             one line per `manami erase` or `retention`, naming nobody (erasure.py)

Parts A and B take any two registered algorithms (``algorithms``; default frac and q, the paper's
design); a participant's session.json keeps theirs, and a rerun asking for others is refused.

Counterbalancing: the participant number (the digits at the end of the id, P03 -> 3) decides: odd
numbers meet A first (order AB), even numbers B first (BA), so consecutive participants alternate
and any even-sized group is balanced. ``order`` overrides it (an id without a number needs it).

A part that is done is never run again: re-running the command resumes with the part still to do.
A part stopped by Ctrl-C is recorded as interrupted at the step it reached, and running the command
again continues it from there (the learner resumes from its saved state; a simulated person is
replayed on the logged actions, so it is the same person, as bored as it was). Any other part
folder that already holds data but is not recorded as done (a failed part, or one whose command was
killed) is refused unless ``redo`` names it; ``redo`` moves the folder aside
(``A-frac.interrupted-<time>``), never deletes it, and runs the part from the start.

Flags given again for a participant that has a ``session.json`` win over the saved values, unless a
part already ran with the saved ones (its length, its runner): then the parts would not compare, and
the run is refused saying so. The pause always follows the flag.
"""

from __future__ import annotations

import os
import re
import time
import zlib
from collections.abc import Callable
from pathlib import Path

import msgspec

from services.common.consent import Scope, check_scopes, describe, session_plan
from services.common.private_files import write_private
from services.experiments.design import PARTS, check_participant
from services.experiments.encryption import is_encrypted, seal_folder, study_keys
from services.experiments.runners import PartRunner, RobotRunner, count_steps
from services.learner.folderlock import LOCK_FILE, FolderLock
from services.learner.registry import check_algorithm

SESSION_FILE = "session.json"
#: a participant added with ``manami participants add`` before their first part
PARTICIPANT_FILE = "participant.json"
ORDERS = ("AB", "BA")


class StudyError(ValueError):
    """A protocol step that cannot go ahead; the message says what and what to do."""


class PartRecord(msgspec.Struct, kw_only=True):
    part: str
    algorithm: str
    folder: str
    seed: int
    status: str = "pending"  # pending, running, done, interrupted, failed
    started: float | None = None
    finished: float | None = None
    steps: int = 0
    detail: str = ""
    #: how long the part has run, over all its runs (a continued part's runs add up)
    seconds: float = 0.0
    #: each run's wall-clock start and end (None: the run's command was killed before it could say);
    #: what a recording made meanwhile holds of this participant (services/experiments/erasure.py)
    runs: list[tuple[float, float | None]] = []

    def describe(self) -> str:
        """The part's status for a person: ``done, 30 steps``, ``interrupted at step 2169``."""
        if self.status == "done":
            return f"done, {self.steps} steps"
        if self.status in ("interrupted", "failed"):
            return f"{self.status} at step {self.steps}"
        return self.status


class SessionRecord(msgspec.Struct, kw_only=True):
    participant: str
    order: str
    runner: str
    duration_seconds: float
    pause_seconds: float
    parts: list[PartRecord]
    #: a simulated part's length in steps (the robot's is ``duration_seconds``)
    steps_per_part: int | None = None

    def part(self, name: str) -> PartRecord:
        return next(p for p in self.parts if p.part == name)

    @property
    def algorithms(self) -> dict[str, str]:
        """Part -> algorithm, A first."""
        return {p.part: p.algorithm for p in sorted(self.parts, key=lambda p: p.part)}

    @property
    def complete(self) -> bool:
        return all(p.status == "done" for p in self.parts)


class ParticipantEntry(msgspec.Struct, frozen=True, kw_only=True):
    """``<study>/<id>/participant.json``: a participant added to the study (``add_participant``)."""

    participant: str
    order: str
    added: float
    #: made by ``new_pseudonym`` (else the experimenter's own id, checked by ``check_pseudonymous``)
    pseudonym: bool = True
    #: what the participant (their parents) consented to (services/common/consent.py); none by
    #: default, and none for a participant.json from before consent was recorded
    consent: tuple[Scope, ...] = ()
    #: in an encrypted study (encryption.py): the X25519 public key their files are sealed with, base64
    #: (the private key is in the experimenter's key store); left out of other studies' files
    public_key: str | msgspec.UnsetType = msgspec.UNSET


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
        raise StudyError(
            f"participant id {participant!r} ends in no number to counterbalance by; pass --order AB or BA"
        )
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


def load_added(study: str | os.PathLike[str], participant: str) -> ParticipantEntry | None:
    """The ``participant.json`` of ``participant`` (None: not added with ``add_participant``)."""
    file = Path(study) / participant / PARTICIPANT_FILE
    if not file.exists():
        return None
    try:
        return msgspec.json.decode(file.read_bytes(), type=ParticipantEntry)
    except msgspec.DecodeError as exc:
        raise StudyError(f"{file}: not a participant record ({exc})") from None


def added_participants(study: str | os.PathLike[str]) -> list[ParticipantEntry]:
    """Every participant added to a study folder (``participant.json``), by id."""
    folder = Path(study)
    found = sorted(file.parent.name for file in folder.glob(f"*/{PARTICIPANT_FILE}")) if folder.is_dir() else []
    return [entry for name in found if (entry := load_added(folder, name)) is not None]


def add_participant(
    study: str | os.PathLike[str],
    participant: str | None = None,
    allow_id: bool = False,
    order: str | None = None,
    consent: tuple[Scope, ...] = (),
) -> ParticipantEntry:
    """Add a participant to ``study``: a new random pseudonym (``participant`` None), whose number
    keeps the study's orders AB and BA balanced, or the experimenter's own id, refused when it
    looks like a name unless ``allow_id``; ``order`` for an id that ends in no number; ``consent``
    their scopes (none by default). Writes ``<study>/<id>/participant.json``, whose order
    ``run_participant`` follows and whose consent the robot's session follows."""
    consent = check_scopes(consent)
    from services.experiments.pseudonyms import check_pseudonymous, new_pseudonym

    folder = Path(study)
    taken = {child.name for child in folder.iterdir()} if folder.is_dir() else set()
    if participant is None:
        orders = {record.participant: record.order for record in (study_sessions(folder) if taken else [])}
        orders |= {entry.participant: entry.order for entry in added_participants(folder)}
        participant = new_pseudonym(taken, orders.values())
        pseudonym = True
    else:
        check_participant(participant)
        check_pseudonymous(participant, allow_id)
        if participant in taken:
            raise StudyError(f"{folder / participant} exists already: {participant} is in the study")
        pseudonym = False
    entry = ParticipantEntry(
        participant=participant,
        order=order_for(participant, order),
        added=time.time(),
        pseudonym=pseudonym,
        consent=consent,
    )
    if is_encrypted(folder):  # their own key, in the store before any file of theirs is sealed with it
        entry = msgspec.structs.replace(entry, public_key=study_keys(folder).new_key(participant))
    save_added(folder, entry)
    return entry


def save_added(study: Path, entry: ParticipantEntry) -> None:
    data = msgspec.json.format(msgspec.json.encode(entry), indent=2) + b"\n"
    write_private(study / entry.participant / PARTICIPANT_FILE, data, durable=True, sync_directory=False)


def set_consent(
    study: str | os.PathLike[str], participant: str, grant: tuple[Scope, ...] = (), withdraw: tuple[Scope, ...] = ()
) -> tuple[ParticipantEntry, tuple[Scope, ...]]:
    """Give (``grant``) or withdraw scopes of a participant's consent in their participant.json;
    returns the new entry and the scopes it had before. A withdrawal holds from the next part (a
    part under way keeps the sensors it started with). A participant run before consent was
    recorded (a session.json and no participant.json) gets a participant.json with their order."""
    from services.common.consent import change_scopes

    check_participant(participant)
    entry = load_added(study, participant)
    session = load_session(study, participant) if entry is None else None
    if session is not None:
        entry = ParticipantEntry(participant=participant, order=session.order, added=time.time(), pseudonym=False)
    if entry is None:
        raise StudyError(
            f"{participant} was not added to {study} (no {PARTICIPANT_FILE}); add them with "
            f"`manami participants add --study {study} --id {participant} --consent ...`"
        )
    updated = msgspec.structs.replace(entry, consent=change_scopes(entry.consent, grant, withdraw))
    save_added(Path(study), updated)
    return updated, entry.consent


def check_new_id(study: str | os.PathLike[str], participant: str, allow_id: bool) -> None:
    """An id that is not in the study yet (no ``participant.json``, no session) gets the check of
    ``check_pseudonymous``; one already there was checked when it came in."""
    from services.experiments.pseudonyms import check_pseudonymous

    here = Path(study) / participant
    if not (here / PARTICIPANT_FILE).exists() and not (here / SESSION_FILE).exists():
        check_pseudonymous(participant, allow_id)


def consent_for_run(study: Path, participant: str, entry: ParticipantEntry | None) -> tuple[Scope, ...]:
    """The consent a robot part of ``participant`` runs with; StudyError, in one line, when there is
    none on record or it does not let them be run (no audio: ``session_plan``)."""
    from services.common.consent import ConsentError

    if entry is None:
        raise StudyError(
            f"{participant}: no consent on record ({study / participant / PARTICIPANT_FILE}); add them with "
            f"`manami participants add --study {study} --id {participant} --consent SCOPES`"
        )
    try:
        session_plan(entry.consent)
    except ConsentError as exc:
        raise StudyError(f"{participant}: {exc}") from None
    return entry.consent


def sealing_key(study: Path, participant: str, entry: ParticipantEntry | None) -> str | None:
    """The public key ``participant``'s files are sealed with in an encrypted study (None: not encrypted);
    StudyError when they have none (not added to it with ``manami participants add``)."""
    if not is_encrypted(study):
        return None
    if entry is None or not isinstance(entry.public_key, str):
        raise StudyError(
            f"{study} is an encrypted study and {participant} has no key in it; add them with "
            f"`manami participants add --study {study} --keys FILE` first"
        )
    return entry.public_key


def load_session(study: str | os.PathLike[str], participant: str) -> SessionRecord | None:
    file = Path(study) / participant / SESSION_FILE
    if not file.exists():
        return None
    try:
        return msgspec.json.decode(file.read_bytes(), type=SessionRecord)
    except msgspec.DecodeError as exc:
        raise StudyError(
            f"{file}: not a session record ({exc}); move it aside to start this participant again"
        ) from None


def save_session(study: Path, record: SessionRecord) -> None:
    data = msgspec.json.format(msgspec.json.encode(record), indent=2) + b"\n"
    write_private(study / record.participant / SESSION_FILE, data, durable=True, sync_directory=False)


def new_session(
    participant: str,
    order: str,
    runner: str,
    duration: float,
    pause: float,
    algorithms: tuple[str, ...] = tuple(PARTS.values()),
    steps_per_part: int | None = None,
) -> SessionRecord:
    seed = participant_seed(participant)
    named = check_algorithms(algorithms)
    parts = [
        PartRecord(part=part, algorithm=named[part], folder=f"{part}-{named[part]}", seed=seed * 2 + index)
        for index, part in enumerate(order)
    ]
    return SessionRecord(
        participant=participant,
        order=order,
        runner=runner,
        duration_seconds=duration,
        pause_seconds=pause,
        parts=parts,
        steps_per_part=steps_per_part,
    )


def apply_flags(
    record: SessionRecord,
    runner: str,
    duration: float | None,
    pause: float | None,
    steps: int | None,
    redo: str | None = None,
) -> list[str]:
    """Flags given again for a saved participant: they win over session.json unless a part (other than
    the one being redone) already ran with the saved values; then StudyError says why. Returns what changed."""
    ran = [p for p in record.parts if p.part != redo and (p.status != "pending" or p.steps)]
    changed = []

    def refuse(what: str) -> StudyError:
        part = ran[0]
        return StudyError(
            f"{what}: {record.participant} part {part.part} ({part.describe()}) ran with the values saved in "
            f"session.json, and parts that ran differently would not compare; leave the flag out, or run this "
            f"participant again in a new study folder (--study)"
        )

    if runner != record.runner:
        if ran:
            raise refuse(f"this run uses the {runner} runner, session.json the {record.runner} runner")
        changed.append(f"runner {runner} (session.json: {record.runner})")
        record.runner = runner
    for flag, field, value in (("--duration", "duration_seconds", duration), ("--steps", "steps_per_part", steps)):
        saved = getattr(record, field)
        if value is None or value == saved:
            continue
        if saved is None:  # not recorded (a session.json from before steps_per_part): nothing to disagree with
            setattr(record, field, value)
            continue
        if ran:
            raise refuse(f"{flag} {value:g} where session.json has {saved:g}")
        setattr(record, field, value)
        changed.append(f"{flag} {value:g} (session.json: {saved:g})")
    if pause is not None and pause != record.pause_seconds:
        changed.append(f"--pause {pause:g} (session.json: {record.pause_seconds:g})")
        record.pause_seconds = pause
    return changed


def countdown(
    seconds: float, say: Callable[[str], None], sleep: Callable[[float], None] = time.sleep, every: float = 1.0
) -> None:
    """The pause between parts, its time left said at the start and every ``every`` seconds (a
    terminal's line is redrawn every second); Ctrl-C ends the whole command."""
    remaining, said = seconds, None
    while remaining > 0:
        if said is None or said - remaining >= every - 1e-9:
            say(f"pause: {remaining:.0f} s left before the next part")
            said = remaining
        step = min(1.0, remaining)
        sleep(step)
        remaining -= step
    say("pause: over")


def run_participant(
    study: str | os.PathLike[str],
    participant: str,
    runner: PartRunner,
    duration_seconds: float | None = None,
    pause_seconds: float | None = None,
    order: str | None = None,
    redo: str | None = None,
    say: Callable[[str], None] = print,
    pause: Callable[[float, Callable[[str], None]], None] = countdown,
    algorithms: tuple[str, ...] | None = None,
    allow_id: bool = False,
) -> SessionRecord:
    """Run the parts of ``participant`` still to do, in their order, and record each in session.json.

    ``duration_seconds`` and ``pause_seconds``: None keeps the saved values (600 s and 120 s for a
    new participant); given, they win or are refused (``apply_flags``). ``algorithms``: part A's and
    part B's (default: the session's, or frac and q for a new one). A participant new to the study
    (not added, no session) whose id looks like a name is refused unless ``allow_id``.

    One run of a participant at a time: the participant's folder is locked for the run
    (services/learner/folderlock.py); a second run of them is refused (``FolderInUse``), naming the first."""
    check_participant(participant)
    check_new_id(study, participant, allow_id)
    if duration_seconds is not None and duration_seconds <= 0:
        raise StudyError(f"duration ({duration_seconds:g} s) must be > 0")
    if pause_seconds is not None and pause_seconds < 0:
        raise StudyError(f"pause ({pause_seconds:g} s) must be >= 0")
    with FolderLock(Path(study) / participant, "manami experiment run"):
        return _run_participant(
            study, participant, runner, duration_seconds, pause_seconds, order, redo, say, pause, algorithms
        )


def _run_participant(
    study: str | os.PathLike[str],
    participant: str,
    runner: PartRunner,
    duration_seconds: float | None,
    pause_seconds: float | None,
    order: str | None,
    redo: str | None,
    say: Callable[[str], None],
    pause: Callable[[float, Callable[[str], None]], None],
    algorithms: tuple[str, ...] | None,
) -> SessionRecord:
    """``run_participant``, its participant's folder held."""
    folder = Path(study)
    record = load_session(folder, participant)
    entry = load_added(folder, participant)
    public_key = sealing_key(folder, participant, entry)
    wanted = order_for(participant, order or (entry.order if entry is not None else None))
    steps = getattr(runner, "steps", None)
    if redo is not None:
        redo = redo.upper()
        if redo not in PARTS:
            raise StudyError(f"redo {redo!r} is not one of {sorted(PARTS)}")
    if record is None:
        record = new_session(
            participant,
            wanted,
            runner.name,
            600.0 if duration_seconds is None else duration_seconds,
            120.0 if pause_seconds is None else pause_seconds,
            algorithms or tuple(PARTS.values()),
            steps,
        )
    else:
        if algorithms is not None and tuple(record.algorithms.values()) != tuple(algorithms):
            raise StudyError(
                f"{participant} already runs parts A, B with {', '.join(record.algorithms.values())} "
                f"(session.json); not {', '.join(algorithms)}"
            )
        if order is not None and record.order != wanted:
            raise StudyError(f"{participant} already runs in order {record.order} (session.json); not {wanted}")
        for change in apply_flags(record, runner.name, duration_seconds, pause_seconds, steps, redo):
            say(f"{participant}: {change}")
    if redo is not None and record.part(redo).status == "done":
        raise StudyError(
            f"{participant} part {redo} is done; its data stays (move the folder aside by hand to redo it)"
        )
    if isinstance(runner, RobotRunner) and runner.meets_a_person:  # a child meets the robot: consent first
        runner.consent = consent_for_run(folder, participant, entry)
        say(f"{participant}: consent {describe(runner.consent)}: {session_plan(runner.consent).describe()}")
    save_session(folder, record)
    ran_one = False
    for part in record.parts:
        if part.status == "done":
            say(f"{participant} part {part.part} ({part.algorithm}) is done already ({part.steps} steps)")
            continue
        data = folder / participant / part.folder
        continuing = False
        if data.exists() and any(data.iterdir()):
            if part.status == "interrupted" and redo != part.part:
                continuing = True
            elif redo != part.part:
                raise StudyError(
                    f"{data} already holds data from an unfinished part {part.part} ({part.describe()}); "
                    f"pass --redo {part.part} to move it aside and run the part again"
                )
            else:
                aside = data.with_name(f"{data.name}.interrupted-{time.strftime('%Y%m%dT%H%M%S')}")
                data.rename(aside)
                if public_key is not None:
                    seal_folder(aside, public_key, participant, skip=frozenset({LOCK_FILE}))
                say(f"moved the unfinished part's data to {aside}")
                part.steps, part.seconds, part.started = 0, 0.0, None
        if ran_one and record.pause_seconds > 0:
            pause(record.pause_seconds, say)
        if ran_one and isinstance(runner, RobotRunner) and runner.meets_a_person:
            # consent read again before the second part: one withdrawn in the pause holds for it
            before, runner.consent = (
                runner.consent,
                consent_for_run(folder, participant, load_added(folder, participant)),
            )
            if runner.consent != before:
                say(f"{participant}: consent now {describe(runner.consent)}: {session_plan(runner.consent).describe()}")
        length = record.duration_seconds
        if continuing:
            length = max(record.duration_seconds - part.seconds, 1.0)
            steps_left = getattr(runner, "steps", None)
            to_go = f"{steps_left - part.steps} simulated steps" if steps_left is not None else runner.describe(length)
            say(f"{participant} part {part.part}: continuing {part.algorithm} after step {part.steps}, {to_go} to go")
        else:
            say(f"{participant} part {part.part}: {part.algorithm}, {runner.describe(length)}")
        part.status, part.detail = "running", ""
        part.started = part.started or time.time()
        part.runs.append((time.time(), None))
        save_session(folder, record)
        began = time.monotonic()
        try:
            result = runner.run(part.algorithm, data, length, part.seed, say)
        except BaseException as exc:
            part.finished, part.seconds = time.time(), part.seconds + time.monotonic() - began
            part.runs[-1] = (part.runs[-1][0], part.finished)
            part.steps = count_steps(data)[0] if data.exists() else 0
            if isinstance(exc, KeyboardInterrupt):
                part.status = "interrupted"
                part.detail = f"stopped by Ctrl-C at step {part.steps}; run the command again to continue it"
            else:
                part.status, part.detail = "failed", f"{type(exc).__name__}: {exc}"
            save_session(folder, record)
            if isinstance(exc, KeyboardInterrupt):
                say(
                    f"{participant} part {part.part} interrupted at step {part.steps}; "
                    f"`manami experiment run {participant}` continues it"
                )
            raise
        if public_key is not None:  # done: sealed before it is recorded as done (sealing again finishes it)
            seal_folder(data, public_key, participant, skip=frozenset({LOCK_FILE}))
        part.status, part.finished, part.steps = "done", time.time(), result.steps
        part.seconds += time.monotonic() - began
        part.runs[-1] = (part.runs[-1][0], part.finished)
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
