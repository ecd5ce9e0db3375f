"""``manami participants``: the children of a study, known by pseudonyms, and what they consented to.

manami participants add --study DIR                                  a new random pseudonym, e.g. P-7KQ3
manami participants add --study DIR --id S07                         the experimenter's own code
manami participants add --study DIR --consent camera,audio,emotion   their consent scopes (default: none)
manami participants consent P-7KQ3 --study DIR --no-consent recording    withdraw a scope (--consent gives one)
manami participants add --study DIR --key-file ~/study-keys.json --note -   what ties them to the child, kept outside
manami participants key P-7KQ3 --study DIR --key-file ~/study-keys.json    show it (--note sets it)

A pseudonym's last digit is the participant number of the counterbalancing rule (odd: part A
first, even: part B first); each new one gets the order the study has fewer of. Whatever ties a
pseudonym to a child goes in the experimenter's key file (services/experiments/keyfile.py: 0600, refused
inside the study folder); ``--note -`` reads the note from standard input, so it stays out of the
shell's history.

Consent scopes (services/common/consent.py): camera, audio, emotion (needs camera), recording. None
is the default: what a child's parents consented to is stated, never assumed. Without audio a
participant is not run on the robot; without emotion or camera the vision service is not started.
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from services.common.consent import MEANING, SCOPES, Scope, describe, scopes_argument
from services.experiments.command_experiment import DEFAULT_STUDY
from services.experiments.encryption import add_keys_argument, use_keys

if TYPE_CHECKING:
    from services.experiments.keyfile import KeyFile

SCOPE_HELP = "; ".join(f"{scope}: {meaning}" for scope, meaning in MEANING.items())


def add_consent_arguments(parser: argparse.ArgumentParser, giving: str) -> None:
    parser.add_argument(
        "--consent",
        type=scopes_argument,
        metavar="SCOPES",
        default=(),
        help=f"{giving} (comma-separated, or all, or none) of {', '.join(SCOPES)}: {SCOPE_HELP}",
    )
    parser.add_argument(
        "--no-consent",
        type=scopes_argument,
        metavar="SCOPES",
        default=(),
        help="scopes not consented to (withdrawn), e.g. --consent all --no-consent recording",
    )


def key_file_argument(parser: argparse.ArgumentParser, what: str, required: bool = False) -> None:
    parser.add_argument(
        "--key-file",
        metavar="FILE",
        required=required,
        help=f"the experimenter's key file (outside the study folder, 0600): {what}",
    )


def add_key_arguments(parser: argparse.ArgumentParser, required: bool = False) -> None:
    key_file_argument(parser, "the note is written there", required)
    parser.add_argument(
        "--note",
        help="what to keep of the participant in the key file, e.g. who they are; - reads it from standard "
        "input (it then stays out of the shell's history)",
    )


def read_note(note: str) -> str:
    """``--note``'s text; ``-``: one line from standard input (asked for in a terminal)."""
    import sys

    if note != "-":
        return note
    if sys.stdin.isatty():
        print("note for the key file: ", end="", flush=True)
    return sys.stdin.readline().rstrip("\n")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", required=True, metavar="ACTION")
    add = sub.add_parser("add", help="add a participant to a study under a new random pseudonym")
    add.add_argument("--study", default=DEFAULT_STUDY, help=f"study folder (default: {DEFAULT_STUDY})")
    add.add_argument("--id", help="the experimenter's own id instead of a random pseudonym (e.g. S07)")
    add.add_argument(
        "--allow-id",
        action="store_true",
        help="accept an --id that looks like a name (a code that says nothing about the child)",
    )
    add.add_argument("--order", choices=["AB", "BA"], help="with an --id that ends in no number: its order")
    add_keys_argument(add)  # an encrypted study's: the participant's new key goes in it
    add_consent_arguments(add, "the scopes consented to (default: none)")
    add_key_arguments(add)
    key = sub.add_parser("key", help="show or set what the experimenter's key file keeps of a participant")
    key.add_argument("participant")
    key.add_argument("--study", default=DEFAULT_STUDY, help=f"study folder (default: {DEFAULT_STUDY})")
    add_key_arguments(key, required=True)
    key.add_argument("--replace", action="store_true", help="replace the note the key file has of them already")
    key.add_argument("--forget", action="store_true", help="remove their entry from the key file")
    consent = sub.add_parser("consent", help="show, give or withdraw a participant's consent scopes")
    consent.add_argument("participant")
    consent.add_argument("--study", default=DEFAULT_STUDY, help=f"study folder (default: {DEFAULT_STUDY})")
    add_consent_arguments(consent, "scopes given now, added to theirs")


def run(args: argparse.Namespace) -> int:
    use_keys(getattr(args, "keys", None))
    return {"add": _add, "consent": _consent, "key": _key}[args.action](args)


def consent_line(participant: str, consent: tuple[Scope, ...]) -> str:
    """What a participant's consent lets the robot do, in one line."""
    from services.common.consent import ConsentError, session_plan

    try:
        plan = session_plan(consent).describe()
    except ConsentError:
        plan = "not run on the robot without audio"
    media = "media may be recorded with --include-media" if "recording" in consent else "no media recorded"
    return f"{participant}: consent {describe(consent)} ({plan}; {media})"


def _add(args: argparse.Namespace) -> int:
    from services.common.consent import change_scopes
    from services.experiments.study import add_participant

    if args.id is None and (args.allow_id or args.order):
        raise ValueError("--allow-id and --order go with --id (a random pseudonym needs neither)")
    if (args.key_file is None) != (args.note is None):
        raise ValueError("--key-file and --note go together: the note is what the key file keeps of them")
    consent = change_scopes((), args.consent, args.no_consent)
    keys, note = None, None
    if args.key_file is not None:
        from services.experiments.keyfile import KeyFile

        keys = KeyFile(args.key_file, args.study)
        keys.check()  # before anything is written: a key file that cannot be used adds nobody
        if args.id is not None and keys.entry(args.id) is not None:
            raise ValueError(
                f"the key file {keys.path} holds an entry of {args.id} already (someone erased without "
                f"--key-file?): `manami participants key {args.id} --key-file ... --forget` removes it"
            )
        note = read_note(args.note)
        if not note.strip():
            raise ValueError("--note is empty: say what to keep of the participant (or leave out --key-file)")
    entry = add_participant(args.study, args.id, allow_id=args.allow_id, order=args.order, consent=consent)
    print(
        f"{entry.participant}: added to {args.study}, order {entry.order}; "
        f"run it with `manami experiment run {entry.participant} --study {args.study}`"
    )
    print(consent_line(entry.participant, entry.consent))
    if isinstance(entry.public_key, str):
        print(f"{entry.participant}: their key is in the study's key store; their files are sealed with it")
    if keys is not None and note is not None:
        keys.set_note(entry.participant, note)
        print(key_line(entry.participant, keys))
    return 0


def key_line(participant: str, keys: KeyFile) -> str:
    """Where the note of ``participant`` was written (never the note: a terminal's scroll-back is no key file)."""
    tightened = f" (it was {keys.was_open}, readable by others: made 0600)" if keys.was_open else ""
    return f"{participant}: note written to the key file {keys.path}{tightened}"


def _key(args: argparse.Namespace) -> int:
    from pathlib import Path

    from services.experiments.design import check_participant
    from services.experiments.erasure import is_participant_folder
    from services.experiments.keyfile import KeyFile

    check_participant(args.participant)
    keys = KeyFile(args.key_file, args.study)
    if args.forget:
        if args.note is not None or args.replace:
            raise ValueError("--forget takes no --note nor --replace")
        held = keys.remove([args.participant])
        print(
            f"{args.participant}: " + ("entry removed from" if held else "no entry in") + f" the key file {keys.path}"
        )
        return 0
    if args.note is None:
        if args.replace:
            raise ValueError("--replace goes with --note")
        entry = keys.entry(args.participant)
        if entry is None:
            raise ValueError(f"the key file {keys.path} holds nothing of {args.participant}")
        print(f"{args.participant}: " + ", ".join(f"{name}: {value}" for name, value in entry.items()))
        return 0
    if not is_participant_folder(Path(args.study) / args.participant):
        raise ValueError(f"{args.participant} is not in the study {args.study}; nothing was written")
    keys.set_note(args.participant, read_note(args.note), replace=args.replace)
    print(key_line(args.participant, keys))
    return 0


def _consent(args: argparse.Namespace) -> int:
    from services.experiments.study import load_added, set_consent

    if not args.consent and not args.no_consent:
        entry = load_added(args.study, args.participant)
        if entry is None:
            raise ValueError(f"{args.participant} was not added to {args.study}")
        print(consent_line(entry.participant, entry.consent))
        return 0
    entry, before = set_consent(args.study, args.participant, args.consent, args.no_consent)
    print(f"{entry.participant}: consent was {describe(before)}, is now {describe(entry.consent)}")
    print(consent_line(entry.participant, entry.consent))
    return 0
