"""``manami export PARTICIPANT --study DIR --out FILE``: everything a study holds about one participant, as one archive.

One zip file, 0600: their folder (step logs, learner states, session summaries, service logs, the copies
set aside), their answers, their messages of each of the study's recordings with the time ranges they
were cut by, their rows of the study report, and ``manifest.json`` with each file's SHA-256
(services/experiments/erasure.py says what is theirs). With ``--key-file``, their entry of the
experimenter's key file too; never without.
"""

from __future__ import annotations

import argparse

from services.experiments.encryption import add_keys_argument, use_keys

from services.experiments.command_experiment import DEFAULT_STUDY
from services.experiments.command_participants import key_file_argument
from services.experiments.erasure import KEY_ENTRY


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("participant", metavar="PARTICIPANT", help="the participant's id, e.g. P-7KQ3")
    parser.add_argument("--study", default=DEFAULT_STUDY, help=f"study folder (default: {DEFAULT_STUDY})")
    add_keys_argument(parser)
    parser.add_argument("--out", required=True, help="the archive to write (a .zip; it must not exist yet)")
    key_file_argument(parser, f"their entry there goes in the archive too ({KEY_ENTRY}); left out without it")


def run(args: argparse.Namespace) -> int:
    use_keys(args.keys)
    from services.experiments.command_erase import key_file
    from services.experiments.erasure import export_participant

    keys = key_file(args)
    entries = export_participant(args.study, args.participant, args.out, keys=keys)
    size = sum(entry["bytes"] for entry in entries)
    print(
        f"wrote {args.out}: {len(entries)} files of {args.participant} ({size} bytes) and manifest.json "
        "with their SHA-256; it is theirs: hand it over as it is, keep no copy"
    )
    return 0
