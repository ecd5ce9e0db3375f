"""The ``manami`` command. Each sub-command is a module with ``add_arguments`` and ``run``."""

from __future__ import annotations

import argparse
import importlib
import sys

#: name -> (module, one-line help). Modules are imported only when their command runs.
COMMANDS: dict[str, tuple[str, str]] = {
    "sim": ("services.sim.command", "run one simulated participant against a learner, offline"),
    "vision": ("services.vision.command", "get DeepFace's emotion weights; see which emotion model is used"),
    "voices": ("services.voice.command", "make the robot's missing voice files from the catalogue (espeak-ng)"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="manami", description="FRAC-Q-learning for social robots")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (module, help_text) in COMMANDS.items():
        command = sub.add_parser(name, help=help_text, description=help_text)
        command.set_defaults(_module=module)
        importlib.import_module(module).add_arguments(command)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(importlib.import_module(args._module).run(args) or 0)
    except KeyboardInterrupt:
        return 130
    except (ValueError, RuntimeError, OSError) as exc:
        # our errors name the file, field or entry that is wrong; a traceback adds nothing for a user
        print(f"manami {args.command}: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
