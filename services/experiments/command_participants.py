"""``manami participants``: the children of a study, known by pseudonyms.

manami participants add --study DIR              a new random pseudonym, e.g. P-7KQ3
manami participants add --study DIR --id S07     the experimenter's own code (refused if it looks like a name)

A pseudonym's last digit is the participant number of the counterbalancing rule (odd: part A
first, even: part B first); each new one gets the order the study has fewer of. Keep whatever ties
a pseudonym to a child outside the study folder, where manami never writes.
"""

from __future__ import annotations

import argparse

from services.experiments.command_experiment import DEFAULT_STUDY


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


def run(args: argparse.Namespace) -> int:
    from services.experiments.study import add_participant

    if args.id is None and (args.allow_id or args.order):
        raise ValueError("--allow-id and --order go with --id (a random pseudonym needs neither)")
    entry = add_participant(args.study, args.id, allow_id=args.allow_id, order=args.order)
    print(
        f"{entry.participant}: added to {args.study}, order {entry.order}; "
        f"run it with `manami experiment run {entry.participant} --study {args.study}`"
    )
    return 0
