"""``manami erase PARTICIPANT --study DIR [--yes]``: every trace of one participant removed from a study.

Their folder (set-aside copies included), their answers, their messages in the study's recordings and
the outputs made from their data go, and with ``--key-file`` their entry of the experimenter's key file; the others' data stays whole; ``erasures.jsonl`` gets a line that
names nobody (services/experiments/erasure.py). It asks first; ``--yes`` does not.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING

from services.experiments.encryption import add_keys_argument, use_keys

from services.experiments.command_experiment import DEFAULT_STUDY
from services.experiments.command_participants import key_file_argument
from services.experiments.erasure import ERASURE_FILE, Erasure, ParticipantData

if TYPE_CHECKING:
    from services.experiments.keyfile import KeyFile


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("participant", metavar="PARTICIPANT", help="the participant's id, e.g. P-7KQ3")
    parser.add_argument("--study", default=DEFAULT_STUDY, help=f"study folder (default: {DEFAULT_STUDY})")
    add_keys_argument(parser)
    parser.add_argument("--yes", action="store_true", help="erase without asking")
    key_file_argument(parser, "their entries there are removed too")


def erase(
    participants: list[ParticipantData],
    why: str,
    yes: bool,
    ask: Callable[[str], str] = input,
    keys: KeyFile | None = None,
) -> Erasure | None:
    """Lock, plan, ask (unless ``yes``), erase: what the erase and retention commands share. None: not erased."""
    from services.experiments.erasure import carry_out, find_participant, held, plan_erasure

    with held(participants, "manami erase"):
        # read again now that nobody can run them: a run that ended meanwhile has its times saved
        erasure = plan_erasure([find_participant(data.study, data.participant) for data in participants], keys)
        print(f"to erase from {erasure.study}, for good:")
        for line in erasure.describe():
            print(f"  {line}")
        print(
            "  (copies of them written elsewhere, e.g. with --out, are not known to the study: remove those yourself"
            + ("" if keys is not None else "; so is your key file: --key-file removes their entry there")
            + ")"
        )
        if not yes:
            try:
                reply = ask("erase? type yes: ")
            except EOFError:
                reply = ""
            if reply.strip().lower() not in ("y", "yes"):
                print("nothing was erased" + ("" if sys.stdin.isatty() else " (pass --yes to erase without asking)"))
                return None
        carry_out(erasure, why)
    return erasure


def key_file(args: argparse.Namespace) -> KeyFile | None:
    """The key file ``--key-file`` names, checked to be the study's (None: not given)."""
    if args.key_file is None:
        return None
    from services.experiments.keyfile import KeyFile

    keys = KeyFile(args.key_file, args.study)
    keys.check()
    return keys


def run(args: argparse.Namespace) -> int:
    use_keys(args.keys)
    from services.experiments.erasure import find_participant

    keys = key_file(args)
    data = find_participant(args.study, args.participant)
    erasure = erase([data], "on request", args.yes, keys=keys)
    if erasure is None:
        return 1
    print(
        f"erased {args.participant} from {args.study}; {args.study}/{ERASURE_FILE} records it by count and "
        "day, without their id"
    )
    return 0
