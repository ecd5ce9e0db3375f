"""One session's learner state and step log, kept consistent through crashes.

The log is the truth and the state a checkpoint the log can replay. Each step the record is
appended to the log (fsynced when durable: the one fsync of a step); then, at most once every
``checkpoint_seconds`` (and when the store closes), the learner state, with the record inside it,
replaces the checkpoint atomically without an fsync of its own. At a person's pace (a step every
few seconds) that is every step; a session running flat out skips the rename, which costs more
than the rest of a step's disk work. A caller that must not hold the step up by the state's write
(the learner host, the single robot's learner) commits with ``defer`` and writes the due checkpoint with ``save_due`` once the
next step is under way. A crash before the next checkpoint, or a power cut that loses
the state's newest write, leaves the log ahead of the state, and the next ``open`` replays the
later steps onto it, which gives exactly the state the run had; a state file a power cut left empty
or torn is set aside and the whole log replayed onto a fresh learner. A torn last line of the log is
cut first. A state one step ahead of its log (folders written before the log came first) gets that
record appended from the checkpoint. So after any crash the log holds every step exactly once, and
the learner resumes exactly.

One session at a time: ``open`` takes the folder's lock (services/learner/folderlock.py) before it
reads anything, and ``close`` lets it go; a second store on a folder in use raises ``FolderInUse``.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable
from pathlib import Path

from protocol.messages import StepRecord
from protocol.steplog import read_steps, step_log_path
from services.common.private_files import open_private, write_private
from services.learner.algorithms import Learner
from services.learner.folderlock import FolderLock
from services.learner.persistence import (
    Checkpoint,
    CheckpointError,
    Checkpointer,
    ResumeRule,
    read_checkpoint,
    snapshot,
)
from services.learner.replay import ReplayMismatch, replay
from services.learner.steplog import StepLog, repair_torn_tail

log = logging.getLogger(__name__)


class SessionStore:
    """``learner-<algorithm>.json`` and ``steps-<algorithm>.jsonl`` in one folder."""

    def __init__(
        self,
        folder: str | os.PathLike[str],
        algorithm: str,
        durable: bool = True,
        checkpoint_seconds: float = 0.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if checkpoint_seconds < 0:
            raise ValueError(f"checkpoint_seconds must be 0 or more, not {checkpoint_seconds}")
        self.folder = Path(folder)
        self.lock = FolderLock(self.folder)
        # no fsync of the state: if a power cut loses its last write, the log (fsynced) is ahead of
        # the state and open() replays it, which gives the same state exactly
        self.checkpointer = Checkpointer(self.folder / f"learner-{algorithm}.json", durable=False, sync_directory=False)
        self.log_path = step_log_path(self.folder, algorithm)
        self.durable = durable
        #: 0: the state is saved after every step; else at most once in that many seconds, and on close
        self.checkpoint_seconds = checkpoint_seconds
        self._clock = clock
        self._saved_at = -float("inf")
        #: the state of the last step committed while no checkpoint was due (``flush`` and ``close`` save it)
        self._unsaved: Checkpoint | None = None
        self._due = False  # ``_unsaved`` is a checkpoint due that ``commit(defer=True)`` left for ``save_due``
        self.steplog: StepLog | None = None
        #: what ``open`` had to mend: a torn line cut (bytes), a record re-appended, lines set aside
        self.repaired_bytes = 0
        self.recovered_records = 0
        self.replayed_records = 0
        self.set_aside_path: Path | None = None

    def open(self, fresh: Learner, resume: ResumeRule = "check") -> tuple[Learner, bool]:
        """The learner to use (restored when the folder has one) and whether it was restored.

        ``resume``: ``Checkpointer.open``'s rule for a state made with other settings."""
        path = self.checkpointer.path
        self.lock.acquire()  # FolderInUse: another session writes here; nothing was read or touched
        try:
            try:
                if path.exists():
                    read_checkpoint(path)  # one that does not even decode is rebuilt from the log
            except CheckpointError as damaged:
                learner, restored = self._rebuild(fresh, damaged), True
            else:
                learner, restored = self.checkpointer.open(fresh, resume=resume)
            self.steplog = StepLog(self.log_path, durable=self.durable)
            learner = self._reconcile(learner)
        except BaseException:
            self.close()
            raise
        return learner, restored

    def _reconcile(self, learner: Learner) -> Learner:
        assert self.steplog is not None
        self.repaired_bytes = self.steplog.repaired_bytes
        logged = self.steplog.last_step()
        pending = self.checkpointer.last_record
        if logged == learner.step:
            return learner
        if logged == learner.step - 1 and pending is not None and pending.step == learner.step:
            self.steplog.append(pending)
            self.recovered_records = 1
            log.warning("%s: step %d was saved but not logged (a crash); logged it now", self.log_path, pending.step)
            return learner
        if logged > learner.step:
            return self._catch_up(learner)
        raise CheckpointError(
            f"{self.log_path}: ends at step {logged} but the learner state {self.checkpointer.path} is at "
            f"step {learner.step}; the log is missing steps, so this folder does not belong together"
        )

    def commit(self, learner: Learner, record: StepRecord, save: bool = True, defer: bool = False) -> None:
        """Close one step: log the record (durable: fsynced), then save the state when a checkpoint
        is due (``checkpoint_seconds``; never when ``save`` is False: the caller saves at the end).

        ``defer``: a due checkpoint is kept for ``save_due``, which the caller runs once it has told
        others of the step, so the state's write is not part of the step (the log already holds it)."""
        if self.steplog is None:
            raise RuntimeError("SessionStore.commit before open")
        self.steplog.append(record)
        if not save:
            return
        now = self._clock()
        due = now - self._saved_at >= self.checkpoint_seconds
        if due and not defer:
            self.checkpointer.save(learner, last_record=record)
            self._saved_at, self._unsaved = now, None
        else:  # a copy: by the time it is saved the learner may be in its next step
            self._unsaved = snapshot(learner, record)
            self._due = self._due or due

    def save_due(self) -> None:
        """After ``commit(..., defer=True)``: write the checkpoint if one was due."""
        if self._due:
            self.flush()

    def flush(self) -> None:
        """Save the state of the last step committed, if it is not saved yet."""
        if self._unsaved is not None:
            self.checkpointer.write(self._unsaved)
            self._saved_at, self._unsaved = self._clock(), None
        self._due = False

    def save(self, learner: Learner) -> None:
        self.checkpointer.save(learner)
        self._saved_at, self._unsaved, self._due = self._clock(), None, False

    def close(self) -> None:
        """Save what is not saved yet and close the log (closed also when the save raises)."""
        try:
            if self.steplog is not None:
                try:
                    self.flush()
                finally:  # a state that cannot be written leaves the log, which holds every step, closed
                    self.steplog.close()
                    self.steplog = None
        finally:
            self.lock.release()

    def _rebuild(self, fresh: Learner, damaged: CheckpointError) -> Learner:
        """A state file that does not read while a log exists (a power cut took a write that was never
        fsynced): set it aside and replay the whole log onto ``fresh``. Without a log, or when the log
        does not replay onto ``fresh`` (another seed), the error stands and nothing is touched."""
        path = self.checkpointer.path
        if not self.log_path.exists() or self.log_path.stat().st_size == 0:
            raise damaged
        repair_torn_tail(self.log_path)
        records = list(read_steps(self.log_path))
        try:
            learner = replay(records, fresh)
        except ReplayMismatch as mismatch:
            raise CheckpointError(
                f"{damaged}; and {self.log_path} does not replay onto a fresh learner: {mismatch}"
            ) from None
        aside = path.with_name(f"{path.name}.damaged-{int(time.time())}")
        os.replace(path, aside)
        self.checkpointer.save(learner, last_record=records[-1] if records else None)
        self.replayed_records = len(records)
        log.warning(
            "%s: unreadable (%s); moved to %s and rebuilt from the %d steps of %s",
            path,
            damaged,
            aside.name,
            len(records),
            self.log_path,
        )
        return learner

    def _catch_up(self, learner: Learner) -> Learner:
        """The log is ahead of the saved state (a run that saved sparsely was killed, or a power cut
        lost the last rename): replay the later steps onto the state, which gives exactly the state
        the run had. A log that does not replay is set aside instead, never deleted."""
        later = [record for record in read_steps(self.log_path) if record.step > learner.step]
        step = learner.step
        try:
            learner = replay(later, learner)
        except ReplayMismatch as mismatch:
            log.warning("%s: %s", self.log_path, mismatch)
            learner, _ = self.checkpointer.open(learner)
            self._set_aside_after(step)
            return learner
        self.checkpointer.save(learner, last_record=later[-1])
        self.replayed_records = len(later)
        log.warning("%s: replayed steps %d-%d onto the saved learner state", self.log_path, step + 1, learner.step)
        return learner

    def _set_aside_after(self, step: int) -> None:
        """Keep the log up to ``step`` and move later lines (steps the state never saw) to a side file."""
        assert self.steplog is not None
        self.steplog.close()
        lines = self.log_path.read_bytes().splitlines(keepends=True)
        keep = sum(1 for record in read_steps(self.log_path) if record.step <= step)
        aside = self.log_path.with_name(f"{self.log_path.stem}.after-step-{step}.jsonl")
        with open_private(aside, "ab") as handle:
            handle.writelines(lines[keep:])
            handle.flush()
            os.fsync(handle.fileno())
        write_private(self.log_path, b"".join(lines[:keep]))
        self.set_aside_path = aside
        log.warning(
            "%s: %d logged steps after step %d have no saved learner state; moved them to %s",
            self.log_path,
            len(lines) - keep,
            step,
            aside,
        )
        self.steplog = StepLog(self.log_path, durable=self.durable)

    def __enter__(self) -> SessionStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
