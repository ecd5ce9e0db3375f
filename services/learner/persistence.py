"""The learner's whole state on disk: written atomically after every step, restored exactly.

A file that does not decode, or belongs to another algorithm, catalogue or program, raises
``CheckpointError`` and is left untouched: a study session's learning is never silently lost.
"""

from __future__ import annotations

import glob
import logging
import os
import tempfile
import time
from pathlib import Path
from typing import Literal

import msgspec

from protocol.catalogue import Catalogue
from protocol.codec import decode_json, encode_json
from protocol.messages import StepRecord
from services.learner.steplog import fsync_directory
from services.learner.algorithms import ALGORITHMS, Learner
from services.learner.params import LearnerParams

log = logging.getLogger(__name__)

CHECKPOINT_FORMAT = "manami-learner-checkpoint"
CHECKPOINT_VERSION = 1


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be used; the message names the file and what is wrong."""


class Checkpoint(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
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
    #: the record of the step this state closes, so a log append lost in a crash can be redone
    last_record: StepRecord | None = None


def snapshot(learner: Learner, last_record: StepRecord | None = None) -> Checkpoint:
    version, internal, gauss = learner.rng.getstate()
    return Checkpoint(
        format=CHECKPOINT_FORMAT,
        version=CHECKPOINT_VERSION,
        algorithm=learner.algorithm,
        catalogue=learner.catalogue.digest(),
        params=learner.params,
        seed=learner.seed,
        q=[list(row) for row in learner._rows],
        tau=list(learner.tau),
        penalty_count=learner.penalty_count,
        state=learner.state,
        step=learner.step,
        rng=(version, list(internal), gauss),
        saved_at=time.time(),
        last_record=last_record,
    )


def from_snapshot(checkpoint: Checkpoint, catalogue: Catalogue | None = None, source: str = "<memory>") -> Learner:
    kind = ALGORITHMS.get(checkpoint.algorithm)
    if kind is None:
        raise CheckpointError(f"{source}: algorithm {checkpoint.algorithm!r} is unknown")
    learner = kind(catalogue=catalogue, params=checkpoint.params, seed=checkpoint.seed)
    if checkpoint.catalogue != learner.catalogue.digest():
        raise CheckpointError(
            f"{source}: was made with another action catalogue (digest {checkpoint.catalogue}, "
            f"this one {learner.catalogue.digest()} from {learner.catalogue.source})"
        )
    n_rows, n_cols = len(learner._rows), len(learner._rows[0])
    if len(checkpoint.q) != n_rows or any(len(row) != n_cols for row in checkpoint.q):
        raise CheckpointError(f"{source}: Q-table is not {n_rows} x {n_cols}")
    if len(checkpoint.tau) != len(learner.tau) or any(t < 0 for t in checkpoint.tau):
        raise CheckpointError(f"{source}: tau has {len(checkpoint.tau)} timers, expected {len(learner.tau)} >= 0")
    if not 0 <= checkpoint.state < n_rows or checkpoint.step < 0 or checkpoint.penalty_count < 0:
        raise CheckpointError(f"{source}: state, step or penalty count out of range")
    learner._rows = [list(row) for row in checkpoint.q]
    learner.tau = list(checkpoint.tau)
    learner.penalty_count = checkpoint.penalty_count
    learner.state = checkpoint.state
    learner.step = checkpoint.step
    version, internal, gauss = checkpoint.rng
    try:
        learner.rng.setstate((version, tuple(internal), gauss))
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"{source}: RNG state is damaged: {exc}") from None
    return learner


def _temporary_prefix(path: Path) -> str:
    return f".{path.name}."


def write_atomic(path: Path, data: bytes, durable: bool = True, sync_directory: bool = True) -> None:
    """Replace ``path`` with ``data`` so a reader sees the old file or the new one, never a part.

    ``durable``: the data is on disk before the rename; with ``sync_directory`` the rename too."""
    directory = path.parent
    fd, tmp = tempfile.mkstemp(prefix=_temporary_prefix(path), suffix=".tmp", dir=directory)
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            if durable:
                handle.flush()
                os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    if durable and sync_directory:
        fsync_directory(directory)


def remove_leftovers(path: Path) -> list[Path]:
    """Delete the temporary files a write of ``path`` killed before its rename left behind.

    Such a file never became the state (the rename is the commit), so ``path`` is the truth; left
    alone, every crash in a save would leave one more. Returns what was deleted.
    """
    leftovers = sorted(path.parent.glob(f"{glob.escape(_temporary_prefix(path))}*.tmp"))
    for leftover in leftovers:
        leftover.unlink(missing_ok=True)
    if leftovers:
        log.warning("%s: deleted %d unfinished save(s) a crash left: %s", path, len(leftovers),
                    ", ".join(p.name for p in leftovers))
    return leftovers


def save_learner(
    learner: Learner,
    path: str | os.PathLike[str],
    durable: bool = True,
    last_record: StepRecord | None = None,
    sync_directory: bool = True,
) -> None:
    write_atomic(
        Path(path), encode_json(snapshot(learner, last_record)) + b"\n", durable=durable, sync_directory=sync_directory
    )


def load_learner(path: str | os.PathLike[str], catalogue: Catalogue | None = None) -> Learner:
    return from_snapshot(read_checkpoint(path), catalogue=catalogue, source=str(path))


def read_checkpoint(path: str | os.PathLike[str]) -> Checkpoint:
    file = Path(path)
    try:
        data = file.read_bytes()
    except OSError as exc:
        raise CheckpointError(f"{file}: cannot read the learner state: {exc.strerror}") from None
    try:
        checkpoint = decode_json(data, Checkpoint)
    except msgspec.DecodeError as exc:
        raise CheckpointError(f"{file}: is not a manami learner state (damaged or foreign): {exc}") from None
    if checkpoint.version != CHECKPOINT_VERSION:
        raise CheckpointError(f"{file}: state version {checkpoint.version} is not supported")
    return checkpoint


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

    def open(self, fresh: Learner, expect_algorithm: bool = True) -> tuple[Learner, bool]:
        """The learner to use and whether it was restored; ``fresh`` is used when there is no file."""
        if self.path.parent.is_dir():
            remove_leftovers(self.path)
        if not self.path.exists():
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.save(fresh)
            return fresh, False
        checkpoint = read_checkpoint(self.path)
        restored = from_snapshot(checkpoint, catalogue=fresh.catalogue, source=str(self.path))
        self.last_record = checkpoint.last_record
        if expect_algorithm and restored.algorithm != fresh.algorithm:
            raise CheckpointError(
                f"{self.path}: holds a {restored.algorithm!r} learner, not {fresh.algorithm!r}; "
                "use another data folder or move the file away"
            )
        return restored, True

    def save(self, learner: Learner, last_record: StepRecord | None = None) -> None:
        save_learner(
            learner, self.path, durable=self.durable, last_record=last_record, sync_directory=self.sync_directory
        )
