"""One participant's data in a study: exported as one archive, or erased (GDPR Art. 15 and 17).

What a study folder holds about a participant, all of which ``manami export`` and ``manami erase``
cover (``find_participant``):

- their folder ``<study>/<id>/``: participant.json, session.json, each part's step log, learner
  state, service logs and session summary, and every copy set aside there (``A-frac.interrupted-<time>``
  from ``--redo``, ``steps-*.after-step-N.jsonl`` and ``learner-*.json.damaged-<time>`` from a learner
  that mended its folder). Nothing else of theirs is written outside it but the two below;
- their rows of ``questionnaire.csv`` (an encrypted study's: their own ``answers.csv``, in their folder);
- the messages of the study's recordings (``study_recordings``: every ``*.mcap`` in the study folder
  outside the participants' folders, e.g. ``manami record data/study/recordings/P-7KQ3.mcap``) logged
  while one of their parts ran: each run's wall-clock start and end from session.json
  (``PartRecord.runs``), ``MARGIN`` either side (``time_ranges``).

The study's derived outputs at their default places (``DERIVED``: the analysis tables, the figures,
``report.html``) were made with their data too: the report has their rows, Fig. 7 their Q-tables, and
the means of a small group move by exactly their answers. Those files are everyone's, so export leaves
them out (the participant's own rows of the report go in, ``report-rows.json``) and erase removes them,
to be made again without the erased by ``manami analyze``, ``figures`` and ``report``. Outputs written
elsewhere (``--out``) are not known to the study: the commands say so.

Erase changes nothing until it knows it can do all of it: every recording is read whole and its cut
copy made first (one that does not read whole is refused by name). Then it replaces the recordings
(atomically, one by one), rewrites ``questionnaire.csv`` without the rows, removes the derived outputs
and the folder, and appends one line to ``erasures.jsonl`` (``ErasureRecord``): the day, how many
participants, why, and how much was removed, in counts (in an encrypted study their keys are
destroyed last, crypto-shredding: encryption.py; the record counts them). Not the pseudonym, nor a
hash of it: there are about 110,000 pseudonyms, so a hash is undone by hashing them all, and through
the experimenter's key file it leads to the child; a line that names nobody can be kept as long as
the study is.

The experimenter's key file (services/experiments/keyfile.py, pseudonyms to what the experimenter
keeps; not an encrypted study's key store) lies outside the study: export puts their entry in the
archive only when asked (``--key-file``), and erase removes it only then, first, the record counting
it (``key_file_entries``).
"""

from __future__ import annotations

import contextlib
import datetime
import hashlib
import io
import json
import math
import os
import re
import shutil
import time
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import msgspec

from services.common.private_files import PRIVATE_FILE, open_private, write_private
from services.experiments.design import check_participant
from services.experiments.encryption import KeyStore, is_encrypted, read_bytes, study_keys
from services.experiments.questionnaire import (
    FILE_NAME,
    SEALED_FILE,
    Answer,
    answers_csv,
    sealed_answers,
    study_answers,
    write_answers,
)
from services.experiments.study import (
    PARTICIPANT_FILE,
    SESSION_FILE,
    ParticipantEntry,
    PartRecord,
    SessionRecord,
    StudyError,
    load_added,
    load_session,
)
from services.learner.folderlock import LOCK_FILE, FolderLock

if TYPE_CHECKING:
    from services.experiments.keyfile import KeyFile

#: seconds either side of a run that a recording's messages count as the participant's (the recorder
#: stamps a message when it arrives, a moment after the run's process sent it)
MARGIN = 1.0
ERASURE_FILE = "erasures.jsonl"
#: the study's outputs made from every participant's data, where their commands write them by default
DERIVED = (
    "analysis.md",
    "analysis.csv",
    "analysis-questionnaire.png",
    "figures/fig7-q-tables.png",
    "figures/fig8-talk.png",
    "report.html",
)
MANIFEST = "manifest.json"
#: the archive's member with their entry of the experimenter's key file (only when asked: ``--key-file``)
KEY_ENTRY = "key-file-entry.json"


@dataclass(frozen=True)
class ParticipantData:
    """Where a study holds one participant's data (``find_participant``)."""

    study: Path
    participant: str
    #: their folder, when it is a participant's (it holds a participant.json or a session.json)
    folder: Path | None
    session: SessionRecord | None
    entry: ParticipantEntry | None
    answers: tuple[Answer, ...]

    def files(self) -> list[Path]:
        """Every file in their folder, set-aside copies included, by path; not the folders' lock files
        (a pid and a time, nothing of the child, and ``held`` writes them itself)."""
        if self.folder is None:
            return []
        return sorted(p for p in self.folder.rglob("*") if (p.is_file() or p.is_symlink()) and p.name != LOCK_FILE)


def is_participant_folder(folder: Path) -> bool:
    return folder.is_dir() and ((folder / SESSION_FILE).exists() or (folder / PARTICIPANT_FILE).exists())


def find_participant(study: str | os.PathLike[str], participant: str) -> ParticipantData:
    """Where ``study`` holds ``participant``'s data; StudyError (one line, naming them) when it holds none."""
    folder = Path(study)
    if not folder.is_dir():
        raise StudyError(f"{folder}: no such study folder")
    check_participant(participant)  # an id is a folder name: nothing like ../ gets this far
    here = folder / participant
    if is_encrypted(folder):  # only their own answers, sealed in their folder: no one else's key is needed
        answers = tuple(sealed_answers(folder, here / SEALED_FILE))
    else:
        answers = tuple(a for a in study_answers(folder) if a.participant == participant)
    if not is_participant_folder(here) and not answers:
        raise StudyError(
            f"no participant {participant} in {folder} (no folder with a {SESSION_FILE} or "
            f"{PARTICIPANT_FILE}, no answers in {FILE_NAME}); nothing was changed"
        )
    owned = is_participant_folder(here)
    return ParticipantData(
        study=folder,
        participant=participant,
        folder=here if owned else None,
        session=load_session(folder, participant) if owned else None,
        entry=load_added(folder, participant) if owned else None,
        answers=answers,
    )


def study_participants(study: str | os.PathLike[str]) -> list[str]:
    """Every participant a study holds data of: their folders and the ids in ``questionnaire.csv``."""
    folder = Path(study)
    if not folder.is_dir():
        raise StudyError(f"{folder}: no such study folder")
    folders = {child.name for child in folder.iterdir() if is_participant_folder(child)}
    return sorted(folders | {a.participant for a in study_answers(folder)})


# --- when a participant was there: the times a recording holds them --------------------------------


def part_runs(part: PartRecord) -> list[tuple[float, float | None]]:
    """Each run of ``part`` (start, end); a session.json from before runs were kept gives its first
    start and last end, which covers them all."""
    if part.runs:
        return list(part.runs)
    return [] if part.started is None else [(part.started, part.finished)]


def close_runs(runs: list[tuple[float, float | None]], mtimes: list[float]) -> list[tuple[float, float]]:
    """The runs with an end each, by start. A run whose command was killed (no end) ends at the last
    change to the participant's files (``mtimes``) before their next run began, or at its start."""
    ordered = sorted(runs, key=lambda run: run[0])
    closed = []
    for index, (start, end) in enumerate(ordered):
        if end is None:
            bound = ordered[index + 1][0] if index + 1 < len(ordered) else math.inf
            end = max([m for m in mtimes if start <= m < bound], default=start)
        closed.append((start, end))
    return closed


def time_ranges(data: ParticipantData) -> list[tuple[float, float]]:
    """The wall-clock spans (seconds) in which a recording's messages are this participant's."""
    if data.session is None:
        return []
    runs = [run for part in data.session.parts for run in part_runs(part)]
    mtimes = [file.stat().st_mtime for file in data.files() if file.is_file()]
    return [(start - MARGIN, end + MARGIN) for start, end in close_runs(runs, mtimes)]


def study_recordings(study: Path) -> list[Path]:
    """The study's recordings: every ``*.mcap`` in it outside a participant's folder (those go with it)."""
    found = []
    for file in sorted(study.rglob("*.mcap")):
        top = study / file.relative_to(study).parts[0]
        if not (top != file and is_participant_folder(top)):
            found.append(file)
    return found


def cut_recording(path: Path, ranges: list[tuple[float, float]], inside: bool = False) -> tuple[bytes, int, int]:
    """A copy of the MCAP file ``path`` without the messages logged in ``ranges`` (``inside``: with only
    those), and how many messages it kept and left out. Its header, schemas, channels and metadata are
    copied. A file that does not read whole (a recording cut short) raises ValueError naming it."""
    from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader
    from mcap.writer import Writer

    def in_ranges(log_time: int) -> bool:
        seconds = log_time / 1e9
        return any(low <= seconds <= high for low, high in ranges)

    out = io.BytesIO()
    writer = Writer(out)
    schemas: dict[int, int] = {}
    channels: dict[int, int] = {}
    kept = left_out = 0
    try:
        with path.open("rb") as handle:
            for record in StreamReader(handle).records:
                if isinstance(record, Header):
                    writer.start(profile=record.profile, library=record.library)
                elif isinstance(record, Schema) and record.id not in schemas:  # the summary repeats them
                    schemas[record.id] = writer.register_schema(record.name, record.encoding, record.data)
                elif isinstance(record, Channel) and record.id not in channels:
                    schema = schemas[record.schema_id] if record.schema_id else 0
                    channels[record.id] = writer.register_channel(
                        record.topic, record.message_encoding, schema, record.metadata
                    )
                elif isinstance(record, Message):
                    if in_ranges(record.log_time) != inside:
                        left_out += 1
                        continue
                    writer.add_message(
                        channels[record.channel_id], record.log_time, record.data, record.publish_time, record.sequence
                    )
                    kept += 1
                elif isinstance(record, Attachment) and in_ranges(record.log_time) == inside:
                    writer.add_attachment(
                        record.create_time, record.log_time, record.name, record.media_type, record.data
                    )
                elif isinstance(record, Metadata):
                    writer.add_metadata(record.name, record.metadata)
    except Exception as exc:  # what a torn file raises: McapError, struct.error, a decompressor's own
        raise ValueError(
            f"{path}: not a whole MCAP recording ({type(exc).__name__}: {exc}): one still being recorded, or "
            "whose recorder was killed; the participant's messages cannot be told apart in it, nothing was changed"
        ) from None
    writer.finish()  # type: ignore[no-untyped-call]
    return out.getvalue(), kept, left_out


@contextlib.contextmanager
def held(participants: list[ParticipantData], command: str) -> Iterator[None]:
    """The participants' folders locked (services/learner/folderlock.py), each with every part folder a
    session locks: a participant being run (``experiment run``, ``manami up`` on a part) is refused,
    ``FolderInUse`` naming who runs them, and none is run while their data is read or removed."""
    with contextlib.ExitStack() as stack:
        for data in participants:
            if data.folder is None:
                continue
            folders = [data.folder, *sorted({lock.parent for lock in data.folder.rglob(LOCK_FILE)} - {data.folder})]
            for folder in folders:
                stack.enter_context(FolderLock(folder, command))
        yield


# --- export -------------------------------------------------------------------------------------


def _stamp(seconds: float) -> str:
    return datetime.datetime.fromtimestamp(seconds, datetime.UTC).isoformat(timespec="milliseconds")


def report_rows_json(data: ParticipantData) -> bytes | None:
    """Their rows of the study report (``manami report``): the participants table's and the parts'."""
    if data.session is None:
        return None
    from services.experiments.report import report_rows
    from services.experiments.runners import folder_steps

    assert data.folder is not None
    logs = {part.algorithm: folder_steps(data.folder / part.folder) for part in data.session.parts}
    answers = {a.algorithm: (a.interest, a.boredom_hardness) for a in data.answers}
    row, parts = report_rows(data.study, data.session, answers, {data.participant: logs})
    return json.dumps({"participant": row, "parts": parts}, indent=2).encode() + b"\n"


def export_members(data: ParticipantData) -> list[tuple[str, bytes]]:
    """What the archive holds, as (path in the archive, bytes), the manifest aside: their files at
    their paths in the study (lock files left out: a pid and a time, nothing of the child), their
    answers as ``questionnaire.csv``, each recording's messages of theirs at the recording's path,
    ``time-ranges.json`` and ``report-rows.json``."""
    # an encrypted study's files unsealed: the archive is what is handed over (it is written 0600, outside it)
    members = [(file.relative_to(data.study).as_posix(), read_bytes(file)) for file in data.files()]
    if data.answers:
        members.append((FILE_NAME, answers_csv(list(data.answers)).encode()))
    ranges = time_ranges(data)
    if ranges:
        held_in: dict[str, int] = {}
        for recording in study_recordings(data.study):
            piece, theirs, _ = cut_recording(recording, ranges, inside=True)
            name = recording.relative_to(data.study).as_posix()
            held_in[name] = theirs
            if theirs:
                members.append((name, piece))
        spans = [{"start": _stamp(low), "end": _stamp(high), "start_s": low, "end_s": high} for low, high in ranges]
        note = (
            f"each run of their parts (session.json), {MARGIN:g} s either side: the messages of the study's "
            "recordings logged in these spans are theirs (recordings: how many each holds)"
        )
        body = {"ranges": spans, "recordings": held_in, "note": note}
        members.append(("time-ranges.json", json.dumps(body, indent=2).encode() + b"\n"))
    rows = report_rows_json(data)
    if rows is not None:
        members.append(("report-rows.json", rows))
    return members


def export_participant(
    study: str | os.PathLike[str],
    participant: str,
    out: str | os.PathLike[str],
    now: float | None = None,
    keys: KeyFile | None = None,
) -> list[dict[str, Any]]:
    """Write one zip archive (0600, atomically) of everything ``study`` holds about ``participant``,
    with ``manifest.json`` listing each file, its size and SHA-256; returns the manifest's entries.
    ``keys``: their entry of the experimenter's key file goes in too (``KEY_ENTRY``; one it does not
    hold is refused before anything is written)."""
    data = find_participant(study, participant)
    target = Path(out)
    if target.exists():
        raise StudyError(f"{target} exists already; choose another --out (nothing is overwritten)")
    if target.resolve().is_relative_to(data.study.resolve()):
        # there it would be a copy of their data that erase does not know of
        raise StudyError(f"{target} is inside the study folder {data.study}; write the archive elsewhere")
    with held([data], "manami export"):
        members = export_members(find_participant(study, participant))  # as it is now that none can change it
    if keys is not None:
        entry = keys.entry(participant)
        if entry is None:
            raise StudyError(f"the key file {keys.path} holds nothing of {participant}; nothing was written")
        body = {"participant": participant, "entry": entry}
        members.append((KEY_ENTRY, json.dumps(body, indent=2, ensure_ascii=False).encode() + b"\n"))
    stamp = time.time() if now is None else now
    entries = [
        {"path": name, "bytes": len(content), "sha256": hashlib.sha256(content).hexdigest()}
        for name, content in members
    ]
    manifest = {"participant": participant, "exported": _stamp(stamp), "files": entries}
    members.append((MANIFEST, json.dumps(manifest, indent=2).encode() + b"\n"))
    buffer = io.BytesIO()
    when = time.gmtime(stamp)[:6]
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        for name, content in members:
            info = zipfile.ZipInfo(name, date_time=when)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = (0o100000 | PRIVATE_FILE) << 16  # unpacked 0600 by unzip and the like
            archive.writestr(info, content)
    write_private(target, buffer.getvalue(), durable=True)
    return entries


# --- erase --------------------------------------------------------------------------------------


class ErasureRecord(msgspec.Struct, frozen=True, kw_only=True, omit_defaults=True):
    """One line of ``erasures.jsonl``: what was erased, in counts; nothing that names anyone."""

    date: str  # the UTC day, YYYY-MM-DD
    participants: int
    why: str
    files: int
    answers: int
    recording_messages: int
    #: with ``--key-file``: how many entries were removed from the experimenter's key file (not its
    #: path, which may name someone); left out of the line without it
    key_file_entries: int | None = None
    #: in an encrypted study: how many participants' keys were destroyed (crypto-shredding: any copy
    #: of their sealed files left, a backup's, is unreadable); left out of other studies' records
    keys_destroyed: int | msgspec.UnsetType = msgspec.UNSET


@dataclass(frozen=True)
class Erasure:
    """What erasing participants will do, worked out before anything changes (``plan_erasure``)."""

    study: Path
    participants: tuple[ParticipantData, ...]
    #: each recording that holds their messages: its new content and how many messages it loses
    recordings: tuple[tuple[Path, bytes, int], ...]
    derived: tuple[Path, ...]
    #: the experimenter's key file their entries are removed from (``--key-file``), and whose it holds
    keys: KeyFile | None = None
    keyed: tuple[str, ...] = ()
    #: an encrypted study's key store, whose keys of the participants go last
    store: KeyStore | None = None

    @property
    def files(self) -> list[Path]:
        return [file for data in self.participants for file in data.files()]

    @property
    def answers(self) -> int:
        return sum(len(data.answers) for data in self.participants)

    def describe(self) -> list[str]:
        """What will go, a line each, for the question before it goes."""
        lines = []
        for data in self.participants:
            parts = [f"{len(data.files())} files in {data.folder}" if data.folder is not None else "no folder"]
            if data.answers:
                parts.append(f"{len(data.answers)} answers in {SEALED_FILE if self.store else FILE_NAME}")
            lines.append(f"{data.participant}: " + ", ".join(parts))
        for recording, _, cut in self.recordings:
            lines.append(f"{cut} messages cut out of {recording}")
        if self.keys is not None:
            held = ", ".join(self.keyed) if self.keyed else "none of them"
            lines.append(f"their entries in the key file {self.keys.path}: {held}")
        if self.derived:
            lines.append(
                "made from their data, removed (make them again with manami analyze, figures, report): "
                + ", ".join(str(p) for p in self.derived)
            )
        if self.store is not None:
            keyed = [data.participant for data in self.participants if data.participant in self.store.content.keys]
            if keyed:
                lines.append(f"their keys destroyed in {self.store.path}: {', '.join(keyed)}")
        return lines


def plan_erasure(participants: list[ParticipantData], keys: KeyFile | None = None) -> Erasure:
    """What erasing ``participants`` (of one study) removes, with their entries of the key file ``keys``
    when given; reads every recording and the key file (one that is not the study's is refused),
    changes nothing."""
    study = participants[0].study
    ranges = [span for data in participants for span in time_ranges(data)]
    recordings = []
    if ranges:
        for recording in study_recordings(study):
            kept, _, cut = cut_recording(recording, ranges)
            if cut:
                recordings.append((recording, kept, cut))
    ran = any(data.session is not None or data.answers for data in participants)
    derived = tuple(study / name for name in DERIVED if ran and (study / name).exists())
    keyed: tuple[str, ...] = ()
    if keys is not None:
        held = keys.check()["participants"]
        keyed = tuple(data.participant for data in participants if data.participant in held)
    store = study_keys(study) if is_encrypted(study) else None  # a store missing is refused before any change
    return Erasure(
        study=study,
        participants=tuple(participants),
        recordings=tuple(recordings),
        derived=derived,
        keys=keys,
        keyed=keyed,
        store=store,
    )


def carry_out(erasure: Erasure, why: str, now: float | None = None) -> ErasureRecord:
    """Erase what ``erasure`` names, then append its record to the study's ``erasures.jsonl``. The key
    file's entries go first: a key file that cannot be written stops the erasure before the study changes."""
    study = erasure.study
    files, answers = len(erasure.files), erasure.answers
    key_entries = None
    if erasure.keys is not None:
        key_entries = erasure.keys.remove([data.participant for data in erasure.participants])
    for recording, kept, _ in erasure.recordings:
        write_private(recording, kept, durable=True)
    if answers and erasure.store is None:  # an encrypted study's answers are in the folders
        gone = {data.participant for data in erasure.participants}
        write_answers(study / FILE_NAME, [a for a in study_answers(study) if a.participant not in gone])
    for path in erasure.derived:
        path.unlink(missing_ok=True)
    for data in erasure.participants:
        if data.folder is not None:
            shutil.rmtree(data.folder)
    # the keys last: an erasure stopped midway can be run again, reading what is left with them
    destroyed = [erasure.store.destroy(data.participant) for data in erasure.participants] if erasure.store else []
    day = datetime.datetime.fromtimestamp(time.time() if now is None else now, datetime.UTC)
    record = ErasureRecord(
        date=day.date().isoformat(),
        participants=len(erasure.participants),
        why=why,
        files=files,
        answers=answers,
        recording_messages=sum(cut for _, _, cut in erasure.recordings),
        key_file_entries=key_entries,
        keys_destroyed=sum(destroyed) if erasure.store is not None else msgspec.UNSET,
    )
    with open_private(study / ERASURE_FILE, "ab") as handle:
        handle.write(msgspec.json.encode(record) + b"\n")
        handle.flush()
        os.fsync(handle.fileno())
    return record


# --- retention ----------------------------------------------------------------------------------

_AGE = re.compile(r"^(\d+)d$")


def parse_age(text: str) -> float:
    """``90d`` in seconds; anything else is refused naming it."""
    match = _AGE.match(text.strip())
    if match is None or int(match.group(1)) == 0:
        raise ValueError(f"--older-than {text!r}: give a number of days, e.g. 90d")
    return int(match.group(1)) * 86400.0


def last_seen(data: ParticipantData) -> float | None:
    """When the participant was last in the study: their last run's end, else when they were added;
    None for one with only answers here (no time is known of them)."""
    times = [data.entry.added] if data.entry is not None else []
    if data.session is not None:
        for part in data.session.parts:
            times += [t for run in part_runs(part) for t in run if t is not None]
            times += [t for t in (part.started, part.finished) if t is not None]
    return max(times, default=None)


def older_than(study: str | os.PathLike[str], seconds: float, now: float | None = None) -> tuple[list[str], list[str]]:
    """The participants last seen more than ``seconds`` before ``now``, and those with no time known."""
    moment = time.time() if now is None else now
    old, unknown = [], []
    for participant in study_participants(study):
        seen = last_seen(find_participant(study, participant))
        if seen is None:
            unknown.append(participant)
        elif seen < moment - seconds:
            old.append(participant)
    return old, unknown
