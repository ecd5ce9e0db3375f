"""``manami verify DATA``: does a session's step log belong to its saved learner state?

The log is replayed (``replay.py``) through a fresh learner made from the state's own algorithm,
parameters and seed; it must make every logged choice and reach exactly the saved Q-table, timers,
penalty count, state, step and RNG. One line per session in the folder; the first step that
differs when they do not belong together.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import msgspec

from protocol.catalogue import load_catalogue
from protocol.steplog import StepLogError, read_steps, step_log_path
from services.learner.algorithms import Learner, make_learner
from services.learner.persistence import CheckpointError, from_snapshot, read_checkpoint
from services.learner.replay import ReplayMismatch, replay


class Verdict(msgspec.Struct, frozen=True):
    log: str
    state: str
    steps: int
    ok: bool
    detail: str

    def line(self) -> str:
        names = f"{Path(self.log).name} ({self.steps} steps) and {Path(self.state).name}"
        if self.ok:
            return f"{Path(self.log).parent}: {names} belong together: {self.detail}"
        return f"{Path(self.log).parent}: {names} do not belong together: {self.detail}"


def _differences(replayed: Learner, saved: Learner) -> list[str]:
    """What of the learner state differs (``Learner.to_state``: position, RNG and every table)."""
    ours, theirs = replayed.to_state(), saved.to_state()
    labels = {"state": "state", "step": "step", "penalty_count": "penalty count", "rng": "RNG state"}
    differ = [label for name, label in labels.items() if getattr(ours, name) != getattr(theirs, name)]
    return differ + [
        f"{name} table"
        for name in sorted(set(ours.tables) | set(theirs.tables))
        if ours.tables.get(name) != theirs.tables.get(name)
    ]


def verify_session(log: Path, state: Path, catalogue_path: str | os.PathLike[str] | None = None) -> Verdict:
    """Replay ``log`` against the learner state ``state`` (see the module docstring)."""
    checkpoint = read_checkpoint(state)
    catalogue = load_catalogue(catalogue_path)
    saved = from_snapshot(checkpoint, catalogue=catalogue, source=str(state))
    made = checkpoint.learner
    learner = make_learner(made.algorithm, catalogue=catalogue, params=made.params, seed=made.seed)
    records = list(read_steps(log))

    def verdict(ok: bool, detail: str) -> Verdict:
        return Verdict(log=str(log), state=str(state), steps=len(records), ok=ok, detail=detail)

    at_saved_step = _differences(learner, saved) if made.step == 0 else None
    if at_saved_step:
        return verdict(
            False, f"the saved state is at step 0 but its {', '.join(at_saved_step)} differ from a fresh learner's"
        )
    try:
        for record in records:
            replay([record], learner)
            if learner.step == made.step:
                at_saved_step = _differences(learner, saved)
                if at_saved_step:
                    return verdict(
                        False,
                        f"replayed to step {learner.step}, the saved state's step, its "
                        f"{', '.join(at_saved_step)} differ: the state was not made by this log",
                    )
    except ReplayMismatch as mismatch:
        return verdict(False, f"the first step that differs: {mismatch}")
    last = records[-1].step if records else 0
    if made.step > last:
        return verdict(
            False, f"the saved state is at step {made.step} but the log ends at step {last}: the log is missing steps"
        )
    if at_saved_step is None:
        return verdict(False, f"replaying the log never reached the saved state (step {made.step})")
    if last > made.step:
        return verdict(
            True,
            f"the log replays to the saved state (step {made.step}) and goes on to step "
            f"{last}, which opening the folder replays onto it",
        )
    return verdict(True, f"the log replays exactly to the saved state (step {made.step})")


def sessions_in(folder: Path) -> list[tuple[Path, Path]]:
    """(log, state) pairs in ``folder``: ``steps-<algorithm>.jsonl`` beside ``learner-<algorithm>.json``."""
    if not folder.is_dir():
        raise ValueError(f"{folder}: no such folder")
    pairs: list[tuple[Path, Path]] = []
    for state in sorted(folder.glob("learner-*.json")):
        log = step_log_path(folder, state.stem.removeprefix("learner-"))
        if not log.exists():
            raise ValueError(f"{state}: its step log {log.name} is not in {folder}")
        pairs.append((log, state))
    if not pairs:
        raise ValueError(f"{folder}: no learner state (learner-<algorithm>.json) with its step log to verify")
    return pairs


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("data", metavar="DATA", help="a session's folder (manami up/sim --data, a study part's folder)")
    parser.add_argument(
        "--catalogue",
        metavar="FILE",
        help="the action catalogue the session ran with (default $MANAMI_CATALOGUE, else the built-in)",
    )


def run(args: argparse.Namespace) -> int:
    ok = True
    for log, state in sessions_in(Path(args.data)):
        try:
            result = verify_session(log, state, args.catalogue)
        except (CheckpointError, StepLogError) as exc:
            print(f"{state.parent}: cannot verify: {exc}")
            ok = False
            continue
        print(result.line())
        ok = ok and result.ok
    sys.stdout.flush()
    return 0 if ok else 1
