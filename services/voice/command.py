"""``manami voices``: make the robot's missing voice files from the catalogue with espeak-ng."""

from __future__ import annotations

import argparse

from protocol.catalogue import load_catalogue
from services.voice.voices import build_voices


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--catalogue", help="action catalogue (default: $MANAMI_CATALOGUE or deploy/catalogue.toml)")
    parser.add_argument("--out", default="voices", help="folder of the voice files (default: voices)")
    parser.add_argument(
        "--voice",
        default="en-us",
        help="espeak-ng voice, e.g. en-us, en-gb, ja (with --catalogue deploy/catalogue-ja.toml; default: en-us)",
    )
    parser.add_argument("--speed", type=int, default=150, help="words per minute (default: 150)")
    parser.add_argument("--force", action="store_true", help="make every file again, also existing ones")


def run(args: argparse.Namespace) -> int:
    catalogue = load_catalogue(args.catalogue)
    built = build_voices(catalogue, args.out, voice=args.voice, words_per_minute=args.speed, force=args.force)
    print(
        f"voices: made {len(built.made)}, kept {len(built.kept)} existing, in {args.out}/ "
        f"({catalogue.n_actions} actions of {catalogue.source})"
    )
    return 0
