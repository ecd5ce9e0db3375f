"""The learner's whole state on disk: written atomically after every step, restored exactly.

A file that does not decode, or belongs to another algorithm, catalogue or program, raises
``CheckpointError`` and is left untouched: a study session's learning is never silently lost.
"""

from __future__ import annotations

import glob
import logging
import os
import time
from pathlib import Path
from typing import Literal

import msgspec

from protocol.catalogue import Catalogue
from protocol.codec import decode_json, encode_json
from protocol.errors import Permanent
from protocol.messages import StepRecord
from services.common.private_files import private_folder, temporary_prefix, write_private
from services.learner.algorithms import ALGORITHMS, Learner, LearnerState, LearnerStateError, catalogue_or_default
from services.learner.params import LearnerParams

log = logging.getLogger(__name__)

#: what a start does with a checkpoint made with other settings: refuse it, or resume with its own
ResumeRule = Literal["check", "override"]

CHECKPOINT_FORMAT: Literal["manami-learner-checkpoint"] = "manami-learner-checkpoint"
#: 2: the learner as ``LearnerState`` (any algorithm); 1 (FRAC and Q only) is still read
CHECKPOINT_VERSION = 2


class CheckpointError(RuntimeError, Permanent):
    """A checkpoint that cannot be used; the message names the file and what is wrong."""


class Checkpoint(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    format: Literal["manami-learner-checkpoint"]
    version: int
    catalogue: str
    learner: LearnerState
    saved_at: float
    #: the record of the step this state closes, so a log append lost in a crash can be redone
    last_record: StepRecord | None = None


class _CheckpointV1(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """The first format: a FRAC or Q learner's fields at the top level."""

    format: Literal["manami-learner-checkpoint"]
    version: int
    algorithm: str
    catalogue: str
    params: LearnerParams
    seed: int | None
    q: list[list[float]]
    tau: list[int]
    penalty_count: int
    state: int
    step: int
    rng: tuple[int, list[int], float | None]
    saved_at: float
    last_record: StepRecord | None = None

    def upgraded(self) -> Checkpoint:
        learner = LearnerState(
            algorithm=self.algorithm,
            params=self.params,
            seed=self.seed,
            state=self.state,
            step=self.step,
            penalty_count=self.penalty_count,
            rng=self.rng,
            tables={"q": self.q, "tau": self.tau},
        )
        return Checkpoint(
            format=CHECKPOINT_FORMAT,
            version=CHECKPOINT_VERSION,
            catalogue=self.catalogue,
            learner=learner,
            saved_at=self.saved_at,
            last_record=self.last_record,
        )


class _Header(msgspec.Struct):
    version: int


def snapshot(learner: Learner, last_record: StepRecord | None = None) -> Checkpoint:
    return Checkpoint(
        format=CHECKPOINT_FORMAT,
        version=CHECKPOINT_VERSION,
        catalogue=learner.catalogue.digest(),
        learner=learner.to_state(),
        saved_at=time.time(),
        last_record=last_record,
    )


def from_snapshot(checkpoint: Checkpoint, catalogue: Catalogue | None = None, source: str = "<memory>") -> Learner:
    saved = checkpoint.learner
    kind = ALGORITHMS.get(saved.algorithm)
    if kind is None:
        raise CheckpointError(f"{source}: algorithm {saved.algorithm!r} is unknown")
    catalogue = catalogue_or_default(catalogue)
    if checkpoint.catalogue != catalogue.digest():
        raise CheckpointError(
            f"{source}: was made with another action catalogue (digest {checkpoint.catalogue}, "
            f"this one {catalogue.digest()} from {catalogue.source})"
        )
    try:
        return kind.from_state(saved, catalogue)
    except LearnerStateError as exc:
        raise CheckpointError(f"{source}: {exc}") from None


def resume_differences(fresh: Learner, saved: LearnerState) -> list[tuple[str, object, object]]:
    """(field, value here, value in the checkpoint) for what the configuration and a checkpoint
    disagree on: the algorithm, the seed and every learner parameter."""
    out: list[tuple[str, object, object]] = []
    if fresh.algorithm != saved.algorithm:
        out.append(("learner.algorithm", fresh.algorithm, saved.algorithm))
    if fresh.seed != saved.seed:
        out.append(("learner.seed", fresh.seed, saved.seed))
    for name in fresh.params.__struct_fields__:
        here, there = getattr(fresh.params, name), getattr(saved.params, name)
        if here != there:
            out.append((f"learner.params.{name}", here, there))
    return out


def remove_leftovers(path: Path) -> list[Path]:
    """Delete the temporary files a write of ``path`` killed before its rename left behind.

    Such a file never became the state (the rename is the commit), so ``path`` is the truth; left
    alone, every crash in a save would leave one more. Returns what was deleted.
    """
    leftovers = sorted(path.parent.glob(f"{glob.escape(temporary_prefix(path))}*.tmp"))
    for leftover in leftovers:
        leftover.unlink(missing_ok=True)
    if leftovers:
        log.warning(
            "%s: deleted %d unfinished save(s) a crash left: %s",
            path,
            len(leftovers),
            ", ".join(p.name for p in leftovers),
        )
    return leftovers


def save_learner(
    learner: Learner,
    path: str | os.PathLike[str],
    durable: bool = True,
    last_record: StepRecord | None = None,
    sync_directory: bool = True,
) -> None:
    write_checkpoint(snapshot(learner, last_record), path, durable=durable, sync_directory=sync_directory)


def write_checkpoint(
    checkpoint: Checkpoint, path: str | os.PathLike[str], durable: bool = True, sync_directory: bool = True
) -> None:
    write_private(Path(path), encode_json(checkpoint) + b"\n", durable=durable, sync_directory=sync_directory)


def load_learner(path: str | os.PathLike[str], catalogue: Catalogue | None = None) -> Learner:
    return from_snapshot(read_checkpoint(path), catalogue=catalogue, source=str(path))


def read_checkpoint(path: str | os.PathLike[str]) -> Checkpoint:
    file = Path(path)
    try:
        data = file.read_bytes()
    except OSError as exc:
        raise CheckpointError(f"{file}: cannot read the learner state: {exc.strerror}") from None
    try:
        version = decode_json(data, _Header).version
        if version == 1:
            first: _CheckpointV1 = decode_json(data, _CheckpointV1)
            return first.upgraded()
        if version != CHECKPOINT_VERSION:
            raise CheckpointError(f"{file}: state version {version} is not supported")
        checkpoint: Checkpoint = decode_json(data, Checkpoint)
        return checkpoint
    except msgspec.DecodeError as exc:
        raise CheckpointError(f"{file}: is not a manami learner state (damaged or foreign): {exc}") from None


class Checkpointer:
    """Saves one learner to one file after every step.

    ``open`` restores the learner from the file when it exists, so a restart resumes exactly; a
    file that cannot be used stops the start with ``CheckpointError`` instead of being replaced.
    """

    def __init__(self, path: str | os.PathLike[str], durable: bool = True, sync_directory: bool = True) -> None:
        self.path = Path(path)
        self.durable = durable
        self.sync_directory = sync_directory
        #: the step record saved with the state that ``open`` restored
        self.last_record: StepRecord | None = None

    def open(self, fresh: Learner, expect_algorithm: bool = True, resume: ResumeRule = "check") -> tuple[Learner, bool]:
        """The learner to use and whether it was restored; ``fresh`` is used when there is no file.

        With ``resume="check"`` a file made with another seed or other parameters than ``fresh``
        is refused (``CheckpointError`` names each difference): resuming would silently keep the
        old ones. ``"override"`` resumes anyway, with the checkpoint's."""
        if self.path.parent.is_dir():
            remove_leftovers(self.path)
        if not self.path.exists():
            private_folder(self.path.parent)
            self.save(fresh)
            return fresh, False
        checkpoint = read_checkpoint(self.path)
        saved = checkpoint.learner
        if expect_algorithm and saved.algorithm != fresh.algorithm:
            raise CheckpointError(
                f"{self.path}: holds a {saved.algorithm!r} learner, not {fresh.algorithm!r}; "
                "use another data folder or move the file away"
            )
        restored = from_snapshot(checkpoint, catalogue=fresh.catalogue, source=str(self.path))
        differences = resume_differences(fresh, saved) if expect_algorithm else []
        if differences and resume != "override":
            listed = "; ".join(
                f"{name} is {here!r} here, {there!r} in the checkpoint {self.path}" for name, here, there in differences
            )
            raise CheckpointError(
                f"cannot resume: {listed}. To resume with the checkpoint's values give "
                "--set learner.resume=override; or use another data folder"
            )
        if differences:
            log.warning(
                "%s: resuming with the checkpoint's %s (learner.resume=override)",
                self.path,
                ", ".join(name for name, _, _ in differences),
            )
        self.last_record = checkpoint.last_record
        return restored, True

    def save(self, learner: Learner, last_record: StepRecord | None = None) -> None:
        self.write(snapshot(learner, last_record))

    def write(self, checkpoint: Checkpoint) -> None:
        """Save a ``snapshot`` taken earlier (the learner has gone on since)."""
        write_checkpoint(checkpoint, self.path, durable=self.durable, sync_directory=self.sync_directory)
