"""``manami faults``: run the fault scenarios for real and print one table of what they found."""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import msgspec

from services.faults import SCENARIOS, load
from services.faults.report import FaultReport, table
from services.faults.session import PROBLEM


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "scenarios", nargs="*", metavar="SCENARIO", help=f"which to run (default: all): {', '.join(SCENARIOS)}"
    )
    parser.add_argument("--quick", action="store_true", help="fewer faults each (what the tests run; about 2 min)")
    parser.add_argument(
        "--work",
        metavar="DIR",
        help="keep every robot's folder (logs, step log, state) here; default: a temporary folder",
    )
    parser.add_argument("--json", metavar="FILE", help="also write the reports as JSON")


def run(args: argparse.Namespace) -> int:
    names = args.scenarios or list(SCENARIOS)
    scenarios = {name: load(name) for name in names}  # an unknown name stops here, before anything runs
    reports: list[FaultReport] = []
    with tempfile.TemporaryDirectory(prefix="manami-faults-") as temporary:
        work = Path(args.work) if args.work else Path(temporary)
        work.mkdir(parents=True, exist_ok=True)
        for name, scenario in scenarios.items():
            started = time.monotonic()
            print(f"{name}: running ...", file=sys.stderr, flush=True)
            try:
                found = scenario(work, args.quick)
            except Exception as exc:  # a scenario that cannot finish is a finding, not the end of the run
                found = FaultReport(name=name, notes=f"FAILED: {type(exc).__name__}: {exc}")
            print(f"{name}: done in {time.monotonic() - started:.0f} s", file=sys.stderr, flush=True)
            reports += found if isinstance(found, list) else [found]
    print(table(reports))
    if args.json:
        Path(args.json).write_text(json.dumps(msgspec.to_builtins(reports), indent=2) + "\n")
    bad = [r.name for r in reports if r.steps_lost or r.steps_duplicated or "FAILED" in r.notes or PROBLEM in r.notes]
    return 1 if bad else 0
