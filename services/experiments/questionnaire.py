"""The paper's questionnaire (section 2.2.3): interest and boredom hardness of each part, -3..+3.

A study keeps every participant's answers in one CSV file, ``questionnaire.csv`` in the study folder,
with the columns ``participant, part, algorithm, interest, boredom_hardness``. The same format is
imported; an imported file may give ``part`` (A, B), ``algorithm`` (frac, q) or both (then they must
agree). A file with any bad row is refused whole, with every fault named by line.

An encrypted study (encryption.py) keeps each participant's answers apart instead, in the same format,
sealed with their key: ``<study>/<id>/answers.csv``; erasing them, or their key, leaves no answer behind.
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Callable, Mapping
from pathlib import Path

import msgspec

from services.common.private_files import write_private
from services.experiments.design import PARTICIPANT_ID, PARTS, ParticipantIdError, check_participant
from services.experiments.study import load_session
from services.learner.registry import ALGORITHM_NAMES

ALGORITHM_PART: dict[str, str] = {algorithm: part for part, algorithm in PARTS.items()}
QUESTIONS: tuple[str, ...] = ("interest", "boredom_hardness")
SCALE = range(-3, 4)
#: the paper's answer labels, from +3 down to -3
LABELS: dict[str, tuple[str, ...]] = {
    "interest": (
        "very interested",
        "interested",
        "slightly interested",
        "neutral",
        "not interested slightly",
        "not interested",
        "not interested at all",
    ),
    "boredom_hardness": (
        "very hard to get bored",
        "hard to get bored",
        "slightly hard to get bored",
        "neutral",
        "slightly easy to get bored",
        "easy to get bored",
        "very easy to get bored",
    ),
}
QUESTION_TEXT: dict[str, str] = {
    "interest": "How interested were you in the robot",
    "boredom_hardness": "How hard was it to get bored with the robot",
}
COLUMNS: tuple[str, ...] = ("participant", "part", "algorithm", *QUESTIONS)
FILE_NAME = "questionnaire.csv"
#: an encrypted study's answers of one participant, sealed, in their folder
SEALED_FILE = "answers.csv"


class QuestionnaireError(ValueError):
    """Answers that cannot be used; the message names the file, line, participant or field."""


class Answer(msgspec.Struct, frozen=True):
    participant: str
    part: str
    algorithm: str
    interest: int
    boredom_hardness: int


def parse_score(text: object, question: str) -> int:
    """A 7-point answer: a whole number -3..+3 ("+2", "-1" and " 0 " are fine)."""
    raw = "" if text is None else str(text).strip()
    if not raw:
        raise QuestionnaireError(f"{question}: no answer given (a whole number -3..+3)")
    try:
        value = int(raw)
    except ValueError:
        raise QuestionnaireError(f"{question}: {raw!r} is not a whole number -3..+3") from None
    if value not in SCALE:
        raise QuestionnaireError(f"{question}: {value} is outside the 7-point scale -3..+3")
    return value


def make_answer(
    participant: str,
    part: str | None,
    algorithm: str | None,
    interest: object,
    boredom_hardness: object,
    parts: Mapping[str, str] = PARTS,
) -> Answer:
    """One answer; ``parts`` maps this participant's parts to their algorithms (default: the paper's)."""
    check_participant(participant)
    algorithm_part = {a: p for p, a in parts.items()}
    part = (part or "").strip().upper() or None
    algorithm = (algorithm or "").strip().lower() or None
    if part is None and algorithm is None:
        raise QuestionnaireError("neither part (A, B) nor algorithm (frac, q) is given")
    if part is not None and part not in parts:
        raise QuestionnaireError(f"part {part!r} is not one of {sorted(parts)}")
    if algorithm is not None and algorithm not in algorithm_part:
        known = "" if algorithm in ALGORITHM_NAMES else f" (registered: {', '.join(ALGORITHM_NAMES)})"
        raise QuestionnaireError(f"algorithm {algorithm!r} is not one of this study's {sorted(algorithm_part)}{known}")
    if part is not None and algorithm is not None and parts[part] != algorithm:
        raise QuestionnaireError(f"part {part} is {parts[part]}, not {algorithm}")
    part = part or algorithm_part[algorithm]  # type: ignore[index]
    try:
        return Answer(
            participant,
            part,
            parts[part],
            parse_score(interest, "interest"),
            parse_score(boredom_hardness, "boredom_hardness"),
        )
    except QuestionnaireError as exc:
        raise QuestionnaireError(f"{participant} part {part} {exc}") from None


def parse_answers(
    text: str, source: str = "<memory>", parts_of: Callable[[str], Mapping[str, str]] = lambda participant: PARTS
) -> list[Answer]:
    """The answers of a CSV text; ``parts_of(participant)``: that participant's part -> algorithm."""
    reader = csv.DictReader(io.StringIO(text))
    header = [name.strip() for name in reader.fieldnames or []]
    reader.fieldnames = header
    required = {"participant", *QUESTIONS}
    missing = sorted(required - set(header))
    if missing or not {"part", "algorithm"} & set(header):
        need = missing + ([] if {"part", "algorithm"} & set(header) else ["part or algorithm"])
        raise QuestionnaireError(f"{source}: the header lacks {', '.join(need)} (it has {header})")
    answers: list[Answer] = []
    faults: list[str] = []
    seen: dict[tuple[str, str | None], int] = {}
    for line, row in enumerate(reader, start=2):
        if not any((value or "").strip() for value in row.values() if isinstance(value, str)):
            continue  # a blank line
        try:
            participant = (row.get("participant") or "").strip()
            answer = make_answer(
                participant,
                row.get("part"),
                row.get("algorithm"),
                row.get("interest", ""),
                row.get("boredom_hardness", ""),
                parts=parts_of(participant),
            )
        except (QuestionnaireError, ParticipantIdError) as exc:
            faults.append(f"{source}:{line}: {exc}")
            continue
        key = (answer.participant, answer.part)
        if key in seen:
            faults.append(f"{source}:{line}: {answer.participant} part {answer.part} repeats line {seen[key]}")
            continue
        seen[key] = line
        answers.append(answer)
    if faults:
        raise QuestionnaireError("\n".join(faults))
    return answers


def read_answers(path: str | os.PathLike[str], study: str | os.PathLike[str] | None = None) -> list[Answer]:
    """The answers in a CSV file, checked against ``study``'s sessions (their parts' algorithms) if given."""
    file = Path(path)
    try:
        text = file.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise QuestionnaireError(f"{file}: cannot read the answers: {exc.strerror}") from None
    if study is None:
        return parse_answers(text, source=str(file))
    return parse_answers(text, source=str(file), parts_of=lambda participant: study_parts(study, participant))


def study_parts(study: str | os.PathLike[str], participant: str) -> Mapping[str, str]:
    """Part -> algorithm of a participant: their session's, or the paper's for one not run yet."""
    try:
        record = load_session(study, participant) if PARTICIPANT_ID.match(participant) else None
    except ValueError:
        record = None
    return record.algorithms if record is not None else PARTS


def study_answers(study: str | os.PathLike[str]) -> list[Answer]:
    """The answers recorded in a study folder (none yet: an empty list), by participant and part."""
    from services.experiments.encryption import is_encrypted

    if is_encrypted(study):
        return [a for file in sorted(Path(study).glob(f"*/{SEALED_FILE}")) for a in sealed_answers(study, file)]
    file = Path(study) / FILE_NAME
    return read_answers(file, study) if file.exists() else []


def sealed_answers(study: str | os.PathLike[str], file: Path) -> list[Answer]:
    """One participant's answers in an encrypted study (their ``answers.csv``, unsealed); none: empty."""
    from services.experiments.encryption import read_bytes

    if not file.exists():
        return []
    text = read_bytes(file).decode("utf-8-sig")
    answers = parse_answers(text, source=str(file), parts_of=lambda participant: study_parts(study, participant))
    if any(a.participant != file.parent.name for a in answers):
        raise QuestionnaireError(f"{file}: holds answers of another participant than {file.parent.name}")
    return answers


def answers_csv(answers: list[Answer]) -> str:
    """The answers as ``questionnaire.csv`` holds them, sorted by participant and part."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(COLUMNS)
    for a in sorted(answers, key=lambda a: (a.participant, a.part)):
        writer.writerow([a.participant, a.part, a.algorithm, a.interest, a.boredom_hardness])
    return buffer.getvalue()


def write_answers(path: str | os.PathLike[str], answers: list[Answer]) -> None:
    """Write atomically (a temporary file renamed over the old one), sorted by participant and part."""
    write_private(path, answers_csv(answers), durable=True, sync_directory=False)


def record_answers(study: str | os.PathLike[str], new: list[Answer], replace: bool = False) -> list[Answer]:
    """Add answers to the study's file. An answer already there is kept unless ``replace``. Returns the
    file's answers; an encrypted study's: those of the participants answering (``record_sealed``)."""
    from services.experiments.encryption import is_encrypted

    if is_encrypted(study):
        return record_sealed(Path(study), new, replace)
    file = Path(study) / FILE_NAME
    merged = merge_answers(file, study_answers(study), new, replace)
    write_answers(file, merged)
    return merged


def merge_answers(file: Path, existing: list[Answer], new: list[Answer], replace: bool) -> list[Answer]:
    """``existing`` with ``new`` in; QuestionnaireError naming ``file`` when one would change and not ``replace``."""
    merged = {(a.participant, a.part): a for a in existing}
    clashes = [a for a in new if (a.participant, a.part) in merged and merged[(a.participant, a.part)] != a]
    if clashes and not replace:
        names = ", ".join(f"{a.participant} part {a.part}" for a in clashes)
        raise QuestionnaireError(f"{file}: answers for {names} are already recorded; pass --replace to overwrite")
    for a in new:
        merged[(a.participant, a.part)] = a
    return list(merged.values())


def record_sealed(study: Path, new: list[Answer], replace: bool) -> list[Answer]:
    """``record_answers`` in an encrypted study: each participant's answers sealed in their own file with
    their public key (so recording new ones needs no key store; changing recorded ones reads them, and
    does). Every participant's are checked before any is written."""
    from services.experiments.encryption import seal
    from services.experiments.study import load_added, sealing_key

    writes = []
    for participant in sorted({a.participant for a in new}):
        file = study / participant / SEALED_FILE
        key = sealing_key(study, participant, load_added(study, participant))
        assert key is not None  # an encrypted study's
        theirs = [a for a in new if a.participant == participant]
        writes.append((file, key, participant, merge_answers(file, sealed_answers(study, file), theirs, replace)))
    for file, key, participant, merged in writes:
        write_private(file, seal(key, participant, answers_csv(merged).encode()), durable=True, sync_directory=False)
    return [a for *_, merged in writes for a in merged]


def prompt_answers(
    participant: str,
    ask: Callable[[str], str] = input,
    say: Callable[[str], object] = print,
    parts: Mapping[str, str] = PARTS,
) -> list[Answer]:
    """Ask the four questions at the terminal; a bad answer is explained and asked again."""
    check_participant(participant)
    answers = []
    for part in parts:
        values = {}
        for question in QUESTIONS:
            scale = ", ".join(f"{score:+d} {label}" for score, label in zip(range(3, -4, -1), LABELS[question]))
            say(f"{participant} part {part}: {QUESTION_TEXT[question]}? ({scale})")
            while True:
                try:
                    reply = ask(f"  part {part} {question} (-3..+3): ")
                except EOFError:
                    raise QuestionnaireError(
                        f"no answer for {participant} part {part} {question}; "
                        f"enter them later with `manami experiment answer {participant}`"
                    ) from None
                try:
                    values[question] = parse_score(reply, question)
                    break
                except QuestionnaireError as exc:
                    say(f"  {exc}; please answer again")
        answers.append(make_answer(participant, part, None, **values, parts=parts))
    return answers
