"""``manami participants``: the children of a study, known by pseudonyms, and what they consented to.

manami participants add --study DIR                                  a new random pseudonym, e.g. P-7KQ3
manami participants add --study DIR --id S07                         the experimenter's own code
manami participants add --study DIR --consent camera,audio,emotion   their consent scopes (default: none)
manami participants consent P-7KQ3 --study DIR --no-consent recording    withdraw a scope (--consent gives one)

A pseudonym's last digit is the participant number of the counterbalancing rule (odd: part A
first, even: part B first); each new one gets the order the study has fewer of. Keep whatever ties
a pseudonym to a child outside the study folder, where manami never writes.

Consent scopes (services/common/consent.py): camera, audio, emotion (needs camera), recording. None
is the default: what a child's parents consented to is stated, never assumed. Without audio a
participant is not run on the robot; without emotion or camera the vision service is not started.
"""

from __future__ import annotations

import argparse

from services.common.consent import MEANING, SCOPES, Scope, describe, scopes_argument
from services.experiments.command_experiment import DEFAULT_STUDY
from services.experiments.encryption import add_keys_argument, use_keys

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
    consent = sub.add_parser("consent", help="show, give or withdraw a participant's consent scopes")
    consent.add_argument("participant")
    consent.add_argument("--study", default=DEFAULT_STUDY, help=f"study folder (default: {DEFAULT_STUDY})")
    add_consent_arguments(consent, "scopes given now, added to theirs")


def run(args: argparse.Namespace) -> int:
    use_keys(getattr(args, "keys", None))
    return {"add": _add, "consent": _consent}[args.action](args)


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
    consent = change_scopes((), args.consent, args.no_consent)
    entry = add_participant(args.study, args.id, allow_id=args.allow_id, order=args.order, consent=consent)
    print(
        f"{entry.participant}: added to {args.study}, order {entry.order}; "
        f"run it with `manami experiment run {entry.participant} --study {args.study}`"
    )
    print(consent_line(entry.participant, entry.consent))
    if isinstance(entry.public_key, str):
        print(f"{entry.participant}: their key is in the study's key store; their files are sealed with it")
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
