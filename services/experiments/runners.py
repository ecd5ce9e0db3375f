"""What runs one part of a study: the robot (``manami up``) or a simulated participant (offline session).

A runner takes the algorithm, the part's own folder, a duration and a seed, runs the session and
says how many steps it logged. Both write the step log (``steps*.jsonl``) into the folder, which the
analysis and the figures read.
"""

from __future__ import annotations

import json
import os
import shlex
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import msgspec

from protocol.steplog import read_steps
from services.sim.offline import run_offline_session

if TYPE_CHECKING:
    from protocol.messages import StepRecord
    from services.participant.person import SimulatedPerson


#: seconds `manami up` gets to stop after SIGTERM (it needs under one) before it is killed
STOP_SECONDS = 10.0


class PartResult(msgspec.Struct, frozen=True):
    steps: int
    seconds: float
    log: str | None


class PartRunner(Protocol):
    name: str

    def describe(self, duration_seconds: float) -> str: ...

    def run(
        self, algorithm: str, folder: Path, duration_seconds: float, seed: int, say: Callable[[str], None]
    ) -> PartResult: ...


def step_logs(folder: Path) -> list[Path]:
    """The step logs a part wrote: ``steps*.jsonl`` in its folder or below (whatever layout ``manami up`` uses)."""
    return sorted(folder.rglob("steps*.jsonl"))


def log_steps(log: Path) -> Iterator[StepRecord]:
    """A step log's records; one of an encrypted study's is unsealed with its participant's key (encryption.py)."""
    from services.experiments.encryption import read_bytes

    return read_steps(log, read_bytes(log))


def folder_steps(folder: Path) -> list[StepRecord]:
    """Every step a part logged in ``folder``, in order of its logs."""
    return [record for log in step_logs(folder) for record in log_steps(log)]


def count_steps(folder: Path) -> tuple[int, str | None]:
    logs = step_logs(folder)
    return sum(sum(1 for _ in log_steps(log)) for log in logs), (str(logs[0]) if logs else None)


def read_summary(path: Path) -> dict[str, object]:
    """A part's ``session-summary.json``, unsealed in an encrypted study."""
    from services.experiments.encryption import read_bytes

    summary = json.loads(read_bytes(path))
    return summary if isinstance(summary, dict) else {}


def session_restarts(folder: Path) -> dict[str, int]:
    """The services ``manami up`` restarted during a part (its ``session-summary.json``), with how often."""
    from services.up.command import SUMMARY_FILE

    path = folder / SUMMARY_FILE
    if not path.exists():
        return {}
    restarts = read_summary(path).get("restarts", {})
    return {str(name): int(count) for name, count in restarts.items() if count} if isinstance(restarts, dict) else {}


def session_senses(folder: Path) -> dict[str, str]:
    """The back-end each sensor ran during a part (its ``session-summary.json``): detectors, models, hashes."""
    from services.up.command import SUMMARY_FILE

    path = folder / SUMMARY_FILE
    if not path.exists():
        return {}
    senses = read_summary(path).get("senses", {})
    return {str(name): str(said) for name, said in senses.items()} if isinstance(senses, dict) else {}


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

    def run(
        self, algorithm: str, folder: Path, duration_seconds: float, seed: int, say: Callable[[str], None]
    ) -> PartResult:
        """Run the part, or what is left of it: a folder with logged steps (an interrupted part)
        continues with the same person, taken again through the logged actions."""
        started = time.perf_counter()
        person, logged = self.person_after(folder, seed)
        summary = run_offline_session(
            algorithm, steps=max(self.steps - logged, 0), seed=seed, data_dir=folder, participant=person
        )
        steps, log = count_steps(folder)
        return PartResult(steps=steps, seconds=time.perf_counter() - started, log=log or summary.log_path)

    def person_after(self, folder: Path, seed: int) -> tuple[SimulatedPerson, int]:
        """This part's simulated person as it is after the steps logged in ``folder``, and their number.

        Its draws depend only on the actions presented, so replaying them gives back the same person,
        with the boredom it had; a logged response it would not have given raises RuntimeError."""
        from protocol.catalogue import load_catalogue
        from services.participant.person import SimulatedPerson

        person = SimulatedPerson(load_catalogue(), seed=seed + 1 if self.person_seed is None else self.person_seed)
        records = folder_steps(folder)
        for record in records:
            response = person.respond(record.action)
            if (response.talk_seconds, response.distance_cm, response.emotion) != (
                record.talk_seconds,
                record.distance_cm,
                record.emotion,
            ):
                raise RuntimeError(f"{folder}: step {record.step} was not answered by this simulated person")
        return person, len(records)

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
        records = folder_steps(folder)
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
                record.talk_seconds,
                record.distance_cm,
                record.emotion,
            ):
                raise RuntimeError(f"{folder}: step {record.step} was not answered by this simulated person")
            engagement.append(response.engagement)
        noise = np.random.default_rng([seed, 3]).standard_normal((2, 1)) * answer_noise
        interest, hardness = answer_questionnaire(
            np.array([np.mean(engagement)]), np.array([np.mean(freshness)]), np.array([person.preferences]), noise
        )
        return int(interest[0]), int(hardness[0])


class RobotRunner:
    """Runs ``manami up --algorithm A --duration S --data DIR --set learner.seed=SEED [--config FILE]``
    and waits for it; the part's seed from session.json seeds its learner.

    ``command`` is what starts manami (default: this Python with ``-m services.cli``). Its output goes
    to the terminal, so the operator sees every step. It gets ``grace_seconds`` beyond the duration
    to start and stop; past that it is stopped and the part fails. ``manami up`` restarts a service
    that dies, so a crash costs the part degraded steps, not the part; the restarts are said.
    ``paced`` is the rehearsal: the whole robot with its simulated back-ends and the simulated person
    answering in real time (``manami up --paced``), the same person (``person_seed``) in both parts.

    On the robot (not paced) a child meets it: ``run_participant`` sets ``consent`` from their
    participant.json first (and refuses one with none that lets them run), and ``manami up`` gets
    it as ``--consent``, which leaves out what they did not consent to (services/common/consent.py).
    A rehearsal has nobody in front of the robot and needs no consent.
    """

    def __init__(
        self,
        config: str | None = None,
        command: Sequence[str] | str | None = None,
        grace_seconds: float = 120.0,
        paced: bool = False,
        person_seed: int | None = None,
    ) -> None:
        if command is None:
            self.command = [sys.executable, "-m", "services.cli"]
        elif isinstance(command, str):
            self.command = shlex.split(command)
        else:
            self.command = list(command)
        self.config = config
        self.grace_seconds = grace_seconds
        self.paced = paced
        self.person_seed = person_seed
        self.name = "rehearsal" if paced else "robot"
        self.meets_a_person = not paced
        self.consent: tuple[str, ...] | None = None

    def argv(self, algorithm: str, folder: Path, duration_seconds: float, seed: int | None = None) -> list[str]:
        argv = [
            *self.command,
            "up",
            "--algorithm",
            algorithm,
            "--duration",
            f"{duration_seconds:g}",
            "--data",
            str(folder),
        ]
        if seed is not None:
            argv += ["--set", f"learner.seed={seed}"]
        if self.consent is not None:
            argv += ["--consent", ",".join(self.consent) or "none"]
        if self.paced:
            argv += ["--paced"] + (
                ["--set", f"participant.seed={self.person_seed}"] if self.person_seed is not None else []
            )
        return argv + (["--config", self.config] if self.config else [])

    def describe(self, duration_seconds: float) -> str:
        where = "rehearsed in real time with the simulated person" if self.paced else "on the robot"
        return f"{duration_seconds:g} s {where}"

    def run(
        self, algorithm: str, folder: Path, duration_seconds: float, seed: int, say: Callable[[str], None]
    ) -> PartResult:
        argv = self.argv(algorithm, folder, duration_seconds, seed)
        say("running: " + shlex.join(argv))
        started = time.perf_counter()
        try:
            process = subprocess.Popen(argv)
        except FileNotFoundError:
            raise RuntimeError(f"cannot start {argv[0]!r}: no such program") from None
        try:
            code = process.wait(timeout=duration_seconds + self.grace_seconds)
        except subprocess.TimeoutExpired:
            _stop(process)
            raise RuntimeError(
                f"`manami up` was still running {duration_seconds + self.grace_seconds:g} s after it started "
                f"(duration {duration_seconds:g} s + {self.grace_seconds:g} s grace); it was stopped"
            ) from None
        except KeyboardInterrupt:
            # Ctrl-C at the terminal reached `manami up` too: let it stop its services and say its summary
            _stop(process, interrupted=True)
            raise
        if code != 0:
            raise RuntimeError(
                f"`{shlex.join(argv)}` exited with code {code} (its output is above); the robot part did not complete"
            )
        restarts = session_restarts(folder)
        if restarts:  # manami up kept the part going; the steps around each restart are degraded
            say(f"services restarted during the part: {', '.join(f'{n} {c}x' for n, c in restarts.items())}")
        steps, log = count_steps(folder)
        if steps == 0:
            raise RuntimeError(f"`manami up` finished but wrote no step log (steps*.jsonl) in {folder}")
        return PartResult(steps=steps, seconds=time.perf_counter() - started, log=log)


def _ctrl_c_reached_children() -> bool:
    """Whether a Ctrl-C came from the terminal to our whole process group (its foreground one)."""
    try:
        return os.tcgetpgrp(sys.stdin.fileno()) == os.getpgrp()
    except (OSError, ValueError):
        return False


def _stop(process: subprocess.Popen[bytes], interrupted: bool = False, timeout: float = STOP_SECONDS) -> None:
    """End ``manami up`` as Ctrl-C does (it stops its services in order), killing it only if it hangs.
    A Ctrl-C at the terminal reached it already; a second SIGINT would cut its own stop short."""
    try:
        if not (interrupted and _ctrl_c_reached_children()):
            process.send_signal(signal.SIGINT)
        process.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()
