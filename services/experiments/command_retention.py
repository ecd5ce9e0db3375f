"""``manami retention --study DIR --older-than 90d [--yes]``: erase every participant last seen longer ago.

A participant's age is their last run's end (session.json), or when they were added; one with only
answers in the study has none and is kept, named. Erasing is ``manami erase``'s, for them all at once,
with one question and one line in ``erasures.jsonl``.
"""

from __future__ import annotations

import argparse

from services.experiments.encryption import add_keys_argument, use_keys

from services.experiments.command_experiment import DEFAULT_STUDY
from services.experiments.command_participants import key_file_argument


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--study", default=DEFAULT_STUDY, help=f"study folder (default: {DEFAULT_STUDY})")
    add_keys_argument(parser)
    parser.add_argument(
        "--older-than", required=True, metavar="AGE", help="erase participants last seen longer ago, e.g. 90d"
    )
    parser.add_argument("--yes", action="store_true", help="erase without asking")
    key_file_argument(parser, "their entries there are removed too")


def run(args: argparse.Namespace) -> int:
    use_keys(args.keys)
    from services.experiments.command_erase import erase, key_file
    from services.experiments.erasure import ERASURE_FILE, find_participant, older_than, parse_age

    seconds = parse_age(args.older_than)
    keys = key_file(args)
    old, unknown = older_than(args.study, seconds)
    for participant in unknown:
        print(f"{participant}: only answers in {args.study}, no session time: kept (erase it by name if it must go)")
    if not old:
        print(f"no participant of {args.study} was last seen more than {args.older_than} ago; nothing was erased")
        return 0
    erasure = erase(
        [find_participant(args.study, p) for p in old],
        f"retention: last seen more than {args.older_than} ago",
        args.yes,
        keys=keys,
    )
    if erasure is None:
        return 1
    print(
        f"erased {len(old)} participants from {args.study} ({', '.join(old)}); {args.study}/{ERASURE_FILE} "
        "records it by count and day, without their ids"
    )
    return 0
