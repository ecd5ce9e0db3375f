"""The ``manami`` command. Each sub-command is a module with ``add_arguments`` and ``run``."""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import signal
import sys

from services.common.extras import missing_extra

#: name -> (module, one-line help). Modules are imported only when their command runs.
COMMANDS: dict[str, tuple[str, str]] = {
    "sim": ("services.sim.command", "run one simulated participant against a learner, offline"),
    "experiment": (
        "services.experiments.command_experiment",
        "run the paper's protocol with a participant; record answers",
    ),
    "participants": (
        "services.experiments.command_participants",
        "add a participant to a study under a random pseudonym",
    ),
    "export": (
        "services.experiments.command_export",
        "one archive of everything a study holds about one participant",
    ),
    "erase": ("services.experiments.command_erase", "remove every trace of one participant from a study"),
    "retention": (
        "services.experiments.command_retention",
        "erase the participants of a study last seen longer ago than an age",
    ),
    "analyze": (
        "services.experiments.command_analyze",
        "Welch's t-tests of the questionnaire, as the paper reports them",
    ),
    "figures": ("services.experiments.command_figures", "the paper's Fig. 7 and Fig. 8 from a study's step logs"),
    "virtual": (
        "services.experiments.command_virtual",
        "a virtual experiment: N simulated participants, many algorithms",
    ),
    "plan": ("services.experiments.command_plan", "how many participants a study needs: power of Welch's test"),
    "report": ("services.experiments.command_report", "one self-contained HTML report of a study"),
    "certs": ("services.certs.command", "make the TLS certificates: one per service of a robot, and a PC's (learner)"),
    "run": ("services.run", "run one service (router, audio, range, vision, motion, voice, participant, learner)"),
    "up": ("services.up.command", "start the whole robot as separate processes on loopback"),
    "echo": ("services.tools.echo", "print the messages on a key, decoded, one a line"),
    "inject": ("services.tools.inject", "publish a script of timed, typed messages"),
    "record": ("services.tools.record", "record every message of a robot to an MCAP file"),
    "replay": ("services.tools.replay", "publish the messages of an MCAP recording again"),
    "foxglove": ("services.foxglove.command", "watch a robot live in Foxglove or Lichtblick (WebSocket server)"),
    "status": ("services.tools.status", "ask services what they received and dropped"),
    "dataflow": ("services.tools.dataflow", "what each service publishes and hears: a page with a Mermaid graph"),
    "verify": ("services.learner.verify", "check that a session's step log replays to its saved learner state"),
    "faults": (
        "services.faults.command",
        "kill, restart and cut the robot's processes for real; a table of what survived",
    ),
    "vision": ("services.vision.command", "get DeepFace's emotion weights; see which emotion model is used"),
    "perception": (
        "services.perception.command",
        "measure talk and face finding on your own labelled recordings and photographs",
    ),
    "voices": ("services.voice.command", "make the robot's missing voice files from the catalogue (espeak-ng)"),
}


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser; with ``only``, just that command's module is imported (a service process
    started as ``manami run audio`` must not load SciPy, Matplotlib or the vision models)."""
    parser = argparse.ArgumentParser(prog="manami", description="FRAC-Q-learning for social robots")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (module, help_text) in COMMANDS.items():
        command = sub.add_parser(name, help=help_text, description=help_text)
        command.set_defaults(_module=module, _parser=command)
        if only is None or name == only:
            try:
                importlib.import_module(module).add_arguments(command)
            except ModuleNotFoundError as exc:  # its extra is missing: its help says so, running it too
                line = missing_extra(exc, f"manami {name}", module)
                if line is None:
                    raise
                command.description = f"{help_text}. {line}"
                command.set_defaults(_missing=line)
    return parser


def _exit_while_starting(signum: int, frame: object) -> None:
    # os._exit, not SystemExit: the handler may run inside a callback that swallows exceptions
    # (importlib's module-lock weakref printed "Exception ignored", and the service started after its
    # stop, to be killed); nothing is open yet, the service's own handler comes before its session
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(0)


def parse(words: list[str]) -> argparse.Namespace:
    """The arguments; a word the command does not take is refused by that command (its usage, and a
    hint when the flag belongs elsewhere), not by the top-level parser."""
    chosen = next((word for word in words if not word.startswith("-")), None)
    args, unknown = build_parser(chosen if chosen in COMMANDS else None).parse_known_args(words)
    if unknown and not getattr(args, "_missing", None):  # a command without its extra takes no arguments here
        command: argparse.ArgumentParser = args._parser
        hint = getattr(importlib.import_module(args._module), "unknown_argument_hint", None)
        extra = hint(args, unknown) if hint is not None else None
        command.error(f"unrecognized arguments: {' '.join(unknown)}" + (f"\n{extra}" if extra else ""))
    return args


def chosen_command(words: list[str]) -> str | None:
    """The command ``words`` name (``run``, ``up``, ...), if any."""
    return next((word for word in words if not word.startswith("-")), None)


def main(argv: list[str] | None = None) -> int:
    words = sys.argv[1:] if argv is None else argv
    if chosen_command(words) == "run":
        # a service stopped while it starts (a launcher stopping just after a restart) has nothing to
        # save yet: it exits 0 as it would later; its own handler replaces this one once it runs
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, _exit_while_starting)
    args = parse(words)
    try:
        if getattr(args, "_missing", None):
            print(args._missing, file=sys.stderr)
            return 2
        return int(importlib.import_module(args._module).run(args) or 0)
    except ModuleNotFoundError as exc:
        line = missing_extra(exc, f"manami {args.command}", args._module)
        if line is None:
            raise
        print(line, file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        # stopping already: a second Ctrl-C while the interpreter winds down (waiting for threads)
        # would only print "Exception ignored in: <module 'threading'>" and a traceback
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        return 130
    except (ValueError, RuntimeError, OSError) as exc:
        # our errors name the file, field or entry that is wrong; a traceback adds nothing for a user
        print(f"manami {args.command}: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:
        zenoh = sys.modules.get("zenoh")  # a ZError can only come from a command that imported zenoh
        if zenoh is None or not isinstance(exc, zenoh.ZError):
            raise
        print(f"manami {args.command}: cannot join the bus: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    code = main()
    if chosen_command(sys.argv[1:]) == "run":  # a service, all closed: no interpreter teardown (end_process)
        from services.common.service import end_process

        end_process(code)
    sys.exit(code)
