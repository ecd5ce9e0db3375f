"""What runs one part of a study: the robot (``manami up``) or a simulated participant (offline session).

A runner takes the algorithm, the part's own folder, a duration and a seed, runs the session and
says how many steps it logged. Both write the step log (``steps*.jsonl``) into the folder, which the
analysis and the figures read.
"""

from __future__ import annotations

import json
import shlex
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Protocol

import msgspec

from services.learner.steplog import read_steps
from services.sim.offline import run_offline_session


#: seconds `manami up` gets to stop after SIGTERM (it needs under one) before it is killed
STOP_SECONDS = 10.0


class PartResult(msgspec.Struct, frozen=True):
    steps: int
    seconds: float
    log: str | None


class PartRunner(Protocol):
    name: str

    def describe(self, duration_seconds: float) -> str: ...

    def run(self, algorithm: str, folder: Path, duration_seconds: float, seed: int,
            say: Callable[[str], None]) -> PartResult: ...


def step_logs(folder: Path) -> list[Path]:
    """The step logs a part wrote: ``steps*.jsonl`` in its folder or below (whatever layout ``manami up`` uses)."""
    return sorted(folder.rglob("steps*.jsonl"))


def count_steps(folder: Path) -> tuple[int, str | None]:
    logs = step_logs(folder)
    return sum(sum(1 for _ in read_steps(log)) for log in logs), (str(logs[0]) if logs else None)


def session_restarts(folder: Path) -> dict[str, int]:
    """The services ``manami up`` restarted during a part (its ``session-summary.json``), with how often."""
    from services.up.command import SUMMARY_FILE

    path = folder / SUMMARY_FILE
    if not path.exists():
        return {}
    return {name: count for name, count in json.loads(path.read_text()).get("restarts", {}).items() if count}


class SimulatedRunner:
    """The offline session against a simulated person; the duration is ``steps`` interaction steps.

    ``person_seed`` makes the same simulated person meet both parts of a participant.
    """

    name = "simulated"

    def __init__(self, steps: int, person_seed: int | None = None) -> None:
        if steps < 1:
            raise ValueError(f"steps = {steps}: a simulated part needs at least 1 step")
        self.steps = steps
        self.person_seed = person_seed

    def describe(self, duration_seconds: float) -> str:
        return f"{self.steps} simulated steps"

    def run(self, algorithm: str, folder: Path, duration_seconds: float, seed: int,
            say: Callable[[str], None]) -> PartResult:
        summary = run_offline_session(algorithm, steps=self.steps, seed=seed, data_dir=folder,
                                      person_seed=self.person_seed)
        return PartResult(steps=summary.steps, seconds=summary.seconds, log=summary.log_path)

    def answer(self, folder: Path, seed: int, answer_noise: float = 0.5) -> tuple[int, int]:
        """The simulated person's questionnaire answers (interest, boredom hardness) for this part.

        The person is replayed on the part's logged actions (its draws depend only on them), which
        gives back its engagement and boredom step by step; they are answered as a virtual
        experiment's participants answer (``services.experiments.virtual.answer_questionnaire``).
        """
        import numpy as np

        from protocol.catalogue import load_catalogue
        from services.experiments.virtual import answer_questionnaire
        from services.participant.person import SimulatedPerson

        catalogue = load_catalogue()
        records = [r for log in step_logs(folder) for r in read_steps(log)]
        if not records:
            raise RuntimeError(f"{folder}: no steps logged, nothing to answer about")
        person = SimulatedPerson(catalogue, seed=seed + 1 if self.person_seed is None else self.person_seed)
        engagement, freshness = [], []
        for record in records:
            index = catalogue.index_of[record.action]
            category = catalogue.category_of[index]
            freshness.append((1 - person.category_boredom[category]) * (1 - person.action_boredom[index]))
            response = person.respond(record.action)
            if (response.talk_seconds, response.distance_cm, response.emotion) != (
                    record.talk_seconds, record.distance_cm, record.emotion):
                raise RuntimeError(f"{folder}: step {record.step} was not answered by this simulated person")
            engagement.append(response.engagement)
        noise = np.random.default_rng([seed, 3]).standard_normal((2, 1)) * answer_noise
        interest, hardness = answer_questionnaire(np.array([np.mean(engagement)]), np.array([np.mean(freshness)]),
                                                  np.array([person.preferences]), noise)
        return int(interest[0]), int(hardness[0])


class RobotRunner:
    """Runs ``manami up --algorithm A --duration S --data DIR [--config FILE]`` and waits for it.

    ``command`` is what starts manami (default: this Python with ``-m services.cli``). Its output goes
    to the terminal, so the operator sees every step. It gets ``grace_seconds`` beyond the duration
    to start and stop; past that it is stopped (SIGTERM) and the part fails. ``manami up`` restarts a
    service that dies, so a crash costs the part degraded steps, not the part; the restarts are said.
    """

    name = "robot"

    def __init__(self, config: str | None = None, command: Sequence[str] | str | None = None,
                 grace_seconds: float = 120.0) -> None:
        if command is None:
            self.command = [sys.executable, "-m", "services.cli"]
        elif isinstance(command, str):
            self.command = shlex.split(command)
        else:
            self.command = list(command)
        self.config = config
        self.grace_seconds = grace_seconds

    def argv(self, algorithm: str, folder: Path, duration_seconds: float) -> list[str]:
        argv = [*self.command, "up", "--algorithm", algorithm, "--duration", f"{duration_seconds:g}",
                "--data", str(folder)]
        return argv + (["--config", self.config] if self.config else [])

    def describe(self, duration_seconds: float) -> str:
        return f"{duration_seconds:g} s on the robot"

    def run(self, algorithm: str, folder: Path, duration_seconds: float, seed: int,
            say: Callable[[str], None]) -> PartResult:
        argv = self.argv(algorithm, folder, duration_seconds)
        say("running: " + shlex.join(argv))
        started = time.perf_counter()
        try:
            process = subprocess.Popen(argv)
        except FileNotFoundError:
            raise RuntimeError(f"cannot start {argv[0]!r}: no such program") from None
        try:
            returncode = process.wait(timeout=duration_seconds + self.grace_seconds)
        except subprocess.TimeoutExpired:
            raise RuntimeError(
                f"`manami up` was still running {duration_seconds + self.grace_seconds:g} s after it started "
                f"(duration {duration_seconds:g} s + {self.grace_seconds:g} s grace); it was stopped"
            ) from None
        finally:
            if process.poll() is None:  # overran, or this runner was interrupted: stop it as Ctrl-C would
                process.terminate()
                try:
                    process.wait(timeout=STOP_SECONDS)
                except subprocess.TimeoutExpired:
                    process.kill()
                    process.wait()
        if returncode != 0:
            raise RuntimeError(
                f"`{shlex.join(argv)}` exited with code {returncode} (its output is above); "
                "the robot part did not complete"
            )
        restarts = session_restarts(folder)
        if restarts:  # manami up kept the part going; the steps around each restart are degraded
            say(f"services restarted during the part: {', '.join(f'{n} {c}x' for n, c in restarts.items())}")
        steps, log = count_steps(folder)
        if steps == 0:
            raise RuntimeError(f"`manami up` finished but wrote no step log (steps*.jsonl) in {folder}")
        return PartResult(steps=steps, seconds=time.perf_counter() - started, log=log)
