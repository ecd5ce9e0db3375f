"""``manami experiment``: the paper's protocol for one participant, and the questionnaire.

manami experiment init [--study DIR] [--encrypt --keys FILE]   (a new study; --encrypt: docs/encryption.md)
manami experiment run P03 [--duration 600] [--pause 120] [--simulated --steps 60] [--paced] [--algorithms frac,q]
manami experiment answer P03 [--a 2 1 --b 0 -1]     (interest, boredom hardness per part)
manami experiment import answers.csv [--replace]
manami experiment status
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

from services.common.consent import describe
from services.experiments.design import PARTS
from services.experiments.encryption import (
    EncryptionError,
    add_keys_argument,
    init_study,
    is_encrypted,
    keys_path,
    study_keys,
    use_keys,
)
from services.experiments.questionnaire import (
    FILE_NAME,
    SEALED_FILE,
    make_answer,
    prompt_answers,
    read_answers,
    record_answers,
    study_answers,
)
from services.experiments.runners import PartRunner, RobotRunner, SimulatedRunner
from services.experiments.study import (
    added_participants,
    check_new_id,
    countdown,
    load_session,
    participant_seed,
    run_participant,
    study_sessions,
)
from services.learner.registry import algorithm_help, algorithm_list

DEFAULT_STUDY = "data/study"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", required=True, metavar="ACTION")
    init = sub.add_parser("init", help="set up a new study folder, its participants' files encrypted or not")
    init.add_argument("--study", default=DEFAULT_STUDY, help=f"study folder (default: {DEFAULT_STUDY})")
    init.add_argument(
        "--encrypt",
        action="store_true",
        help="seal each participant's data with their own key (kept in --keys, outside the study folder)",
    )
    add_keys_argument(init)
    run = sub.add_parser(
        "run", help="run parts A (FRAC-Q) and B (Q), or any two algorithms, for a participant, counterbalanced"
    )
    run.add_argument("participant", help="participant id ending in a number, e.g. P03 (odd: A first, even: B first)")
    run.add_argument("--study", default=DEFAULT_STUDY, help=f"study folder (default: {DEFAULT_STUDY})")
    add_keys_argument(run)
    run.add_argument(
        "--duration",
        type=float,
        help="seconds per part on the robot or in a rehearsal (default: session.json's, else 600)",
    )
    run.add_argument(
        "--pause",
        type=float,
        help="seconds of rest between parts (default: session.json's, else 120; 0 with --simulated)",
    )
    run.add_argument("--order", choices=["AB", "BA"], help="override the counterbalanced order")
    run.add_argument("--redo", choices=["A", "B"], help="run an unfinished part again (its old data is moved aside)")
    run.add_argument(
        "--algorithms",
        type=algorithm_list,
        metavar="A,B",
        help=f"part A's and part B's algorithms (default: frac,q, the paper's; a participant already "
        f"started keeps theirs): {algorithm_help()}",
    )
    run.add_argument("--config", help="config file passed to `manami up --config`")
    run.add_argument(
        "--allow-id",
        action="store_true",
        help="accept a participant id that looks like a name (a code that says nothing about the child)",
    )
    run.add_argument(
        "--robot-command", help="how to start manami for a robot part (default: this Python -m services.cli)"
    )
    run.add_argument(
        "--simulated",
        action="store_true",
        help="a simulated participant instead of the robot, offline and as fast as it goes",
    )
    run.add_argument(
        "--paced",
        action="store_true",
        help="rehearse in real time without hardware: the whole robot "
        "with its simulated back-ends and the simulated person answering at a person's pace",
    )
    run.add_argument("--steps", type=int, help="with --simulated: steps per part (default: session.json's, else 60)")
    run.add_argument(
        "--questionnaire",
        choices=["prompt", "skip", "simulated"],
        help="after both parts: ask at the terminal (the default on the robot), skip, or let the "
        "simulated person answer (the default with --simulated)",
    )
    answer = sub.add_parser("answer", help="record a participant's questionnaire answers")
    answer.add_argument("participant")
    answer.add_argument("--study", default=DEFAULT_STUDY)
    add_keys_argument(answer)
    answer.add_argument("--a", nargs=2, metavar=("INTEREST", "BOREDOM"), help="part A's answers, -3..+3")
    answer.add_argument("--b", nargs=2, metavar=("INTEREST", "BOREDOM"), help="part B's answers, -3..+3")
    answer.add_argument("--replace", action="store_true", help="overwrite answers already recorded")
    answer.add_argument(
        "--allow-id",
        action="store_true",
        help="accept a participant id that looks like a name (a code that says nothing about the child)",
    )
    imports = sub.add_parser(
        "import", help="import answers from a CSV file (participant,part|algorithm,interest,boredom_hardness)"
    )
    imports.add_argument("csv")
    imports.add_argument("--study", default=DEFAULT_STUDY)
    add_keys_argument(imports)
    imports.add_argument("--replace", action="store_true", help="overwrite answers already recorded")
    imports.add_argument(
        "--allow-id",
        action="store_true",
        help="accept a participant id that looks like a name (a code that says nothing about the child)",
    )
    status = sub.add_parser("status", help="list the participants of a study: order, parts done, answers")
    status.add_argument("--study", default=DEFAULT_STUDY)
    add_keys_argument(status)


def run(args: argparse.Namespace) -> int:
    use_keys(args.keys)
    actions = {"init": _init, "run": _run, "answer": _answer, "import": _import, "status": _status}
    return actions[args.action](args)


def _init(args: argparse.Namespace) -> int:
    if args.keys is not None and not args.encrypt:
        raise ValueError("--keys names an encrypted study's key store: it goes with --encrypt")
    design = init_study(args.study, args.encrypt, args.keys)
    if not design.encrypted:
        print(f"{args.study}: a new study, its files in the clear (private to you: 0600, 0700)")
        return 0
    store = keys_path(args.keys, args.study)
    print(
        f"{args.study}: a new encrypted study; each participant added gets their own key in {store}. "
        "Keep that file off the robot where you can, and back it up: without it nothing sealed can be read"
    )
    return 0


def _say(message: str) -> None:
    """Lines as they come; at a terminal the pause's countdown redraws one line."""
    if message.startswith("pause: ") and sys.stdout.isatty():
        print(f"\r\x1b[2K{message}", end="\n" if message == "pause: over" else "", flush=True)
    else:
        print(message, flush=True)


def _pause(seconds: float, say: Callable[[str], None]) -> None:
    # every second at a terminal (one line redrawn); into a pipe or a file every 10 s
    countdown(seconds, say, every=1.0 if sys.stdout.isatty() else 10.0)


def _run(args: argparse.Namespace) -> int:
    if args.simulated and args.paced:
        raise ValueError(
            "--simulated (offline, as fast as it goes) and --paced (a rehearsal in real time) exclude each other"
        )
    if args.simulated and args.duration is not None:
        raise ValueError(
            "--duration is the length of a part on the robot or in a rehearsal; a --simulated part lasts --steps steps"
        )
    if not args.simulated and args.steps is not None:
        raise ValueError(
            "--steps is the length of a --simulated part; on the robot or in a rehearsal a part "
            "lasts --duration seconds"
        )
    person_seed = participant_seed(args.participant) + 1
    if args.simulated:
        saved = load_session(args.study, args.participant)
        steps = args.steps or (saved.steps_per_part if saved is not None and saved.steps_per_part else 60)
        runner: PartRunner = SimulatedRunner(steps, person_seed=person_seed)
    else:
        runner = RobotRunner(
            config=args.config,
            command=args.robot_command,
            paced=args.paced,
            person_seed=person_seed if args.paced else None,
        )
    questionnaire = args.questionnaire or ("simulated" if args.simulated else "prompt")
    if questionnaire == "simulated" and not args.simulated:
        raise ValueError("--questionnaire simulated needs --simulated (a person on the robot answers for themselves)")
    if questionnaire == "simulated" and is_encrypted(args.study):
        study_keys(args.study)  # the simulated person reads its sealed parts to answer: the store, before they run
    pause = args.pause
    if pause is None and args.simulated and load_session(args.study, args.participant) is None:
        pause = 0.0  # nobody to rest
    try:
        record = run_participant(
            args.study,
            args.participant,
            runner,
            args.duration,
            pause,
            args.order,
            args.redo,
            say=_say,
            pause=_pause,
            algorithms=tuple(args.algorithms) if args.algorithms else None,
            allow_id=args.allow_id,
        )
    except KeyboardInterrupt:
        print(f"\n{args.participant}: stopped; `manami experiment status` shows where", file=sys.stderr)
        return 130
    print(
        f"{record.participant}: order {record.order}; "
        + ", ".join(f"part {p.part} ({p.algorithm}) {p.status}, {p.steps} steps" for p in record.parts)
    )
    if questionnaire == "simulated" and record.complete:
        assert isinstance(runner, SimulatedRunner)  # checked above: a simulated questionnaire needs --simulated
        answers = []
        for part in sorted(record.parts, key=lambda p: p.part):
            interest, hardness = runner.answer(Path(args.study) / record.participant / part.folder, part.seed)
            answers.append(
                make_answer(record.participant, part.part, None, interest, hardness, parts=record.algorithms)
            )
        recorded = {(a.participant, a.part) for a in study_answers(args.study)}
        if all((a.participant, a.part) in recorded for a in answers):
            print(f"{record.participant}: answers already recorded; kept")
        else:
            record_answers(args.study, answers)
            print(
                f"{record.participant}: the simulated person answered "
                + ", ".join(
                    f"part {a.part} interest {a.interest:+d}, boredom hardness {a.boredom_hardness:+d}" for a in answers
                )
            )
    if questionnaire == "prompt" and record.complete:
        if not sys.stdin.isatty():
            print(f"not a terminal: record the answers with `manami experiment answer {record.participant}`")
            return 0
        answers = prompt_answers(record.participant, parts=record.algorithms)
        record_answers(args.study, answers)
        print(f"answers recorded in {args.study}/{FILE_NAME}")
    return 0


def _answer(args: argparse.Namespace) -> int:
    if (args.a is None) != (args.b is None):
        raise ValueError("give both --a and --b, or neither (to be asked at the prompt)")
    check_new_id(args.study, args.participant, args.allow_id)
    session = load_session(args.study, args.participant)
    parts = session.algorithms if session is not None else PARTS
    if args.a is not None:
        answers = [
            make_answer(args.participant, "A", None, args.a[0], args.a[1], parts=parts),
            make_answer(args.participant, "B", None, args.b[0], args.b[1], parts=parts),
        ]
    else:
        answers = prompt_answers(args.participant, parts=parts)
    record_answers(args.study, answers, replace=args.replace)
    print(f"recorded {len(answers)} answers for {args.participant} in {args.study}/{FILE_NAME}")
    return 0


def _import(args: argparse.Namespace) -> int:
    answers = read_answers(args.csv, args.study)
    for participant in sorted({answer.participant for answer in answers}):
        check_new_id(args.study, participant, args.allow_id)
    merged = record_answers(args.study, answers, replace=args.replace)
    where = f"sealed in each participant's {SEALED_FILE}" if is_encrypted(args.study) else f"{args.study}/{FILE_NAME}"
    print(f"imported {len(answers)} answers from {args.csv}; {where} holds {len(merged)} of theirs")
    return 0


def answered(parts: set[str]) -> str:
    """Which parts' answers are in: ``both``, ``A only``, ``B only``, ``none``."""
    if parts >= {"A", "B"}:
        return "both"
    return f"{''.join(sorted(parts))} only" if parts else "none"


def _status(args: argparse.Namespace) -> int:
    answers: dict[str, set[str]] = {}
    try:
        recorded = study_answers(args.study)
        sealed = ""
    except EncryptionError as exc:  # an encrypted study without its key store: everything but the answers
        recorded, sealed = [], str(exc)
    for answer in recorded:
        answers.setdefault(answer.participant, set()).add(answer.part)
    sessions = {record.participant: record for record in study_sessions(args.study)}
    added = {entry.participant: entry for entry in added_participants(args.study)}
    everyone = sorted(set(sessions) | set(answers) | set(added))
    print(f"{'participant':<12} {'order':<5} {'part A':<28} {'part B':<28} {'runner':<10} {'answers in':<10} consent")
    for participant in everyone:
        record = sessions.get(participant)
        if record is None and participant in added:  # `manami participants add`, no part run yet
            cells, order, runner = {"A": "not run yet", "B": "not run yet"}, added[participant].order, "-"
        elif record is None:  # answers recorded (answer, import) for a session run elsewhere
            cells, order, runner = {"A": "no session here", "B": "no session here"}, "-", "-"
        else:
            cells = {p.part: f"{p.algorithm}: {p.describe()}" for p in record.parts}
            order, runner = record.order, record.runner
        # consent: participant.json's scopes; "-": none on record (not added with `participants add`)
        consent = describe(added[participant].consent) if participant in added else "-"
        said = "sealed" if sealed and (Path(args.study) / participant / SEALED_FILE).exists() else None
        print(
            f"{participant:<12} {order:<5} {cells['A']:<28} {cells['B']:<28} {runner:<10} "
            f"{said or answered(answers.get(participant, set())):<10} {consent}"
        )
    orders = [r.order for r in sessions.values()]
    complete = sum(r.complete for r in sessions.values())
    with_answers = sum(answers.get(p, set()) >= {"A", "B"} for p in everyone)
    print(
        f"{len(everyone)} participants ({len(sessions)} with sessions here, {complete} complete; "
        f"{with_answers} with both parts' answers); order AB {orders.count('AB')}, BA {orders.count('BA')}"
    )
    if sealed:
        print(f"answers not shown: {sealed}")
    return 0
