"""One session per data folder (services/learner/folderlock.py) in one process: two open files of
the lock are two holders to the kernel (flock), so a second lock, or a second store, is refused."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from services.learner.algorithms import FracQLearning
from services.learner.folderlock import INHERITED_FD, LOCK_FILE, FolderInUse, FolderLock, Holder, this_command
from services.learner.store import SessionStore
from services.sim.offline import run_offline_session


def test_a_second_lock_on_a_folder_is_refused_naming_the_folder_and_the_holder(tmp_path: Path) -> None:
    with FolderLock(tmp_path, "manami up"):
        with pytest.raises(FolderInUse) as refused:
            FolderLock(tmp_path, "manami run learner").acquire()
    message = str(refused.value)
    assert message.startswith(f"{tmp_path} is in use by another session (pid {os.getpid()}, `manami up`, since ")
    assert message.endswith("): one session per data folder; stop that one first, or choose another data folder")
    assert "\n" not in message


def test_a_lock_let_go_is_taken_by_the_next_session_with_nothing_to_take_over(tmp_path: Path) -> None:
    first = FolderLock(tmp_path, "manami up").acquire()
    assert stat.S_IMODE((tmp_path / LOCK_FILE).stat().st_mode) == 0o600
    first.release()
    assert (tmp_path / LOCK_FILE).read_bytes() == b""  # a clean end names no holder
    with FolderLock(tmp_path, "manami sim") as second:
        assert second.took_over is None


def test_a_lock_left_by_a_crash_is_taken_over_and_its_holder_named(tmp_path: Path) -> None:
    crashed = FolderLock(tmp_path, "manami up").acquire()
    crashed.drop()  # as a killed process leaves it: the kernel let go, the file still names it
    with FolderLock(tmp_path, "manami up") as next_one:
        assert isinstance(next_one.took_over, Holder)
        assert (next_one.took_over.pid, next_one.took_over.command) == (os.getpid(), "manami up")


def test_a_lock_handed_down_is_held_by_the_child_of_that_folder_only(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``manami up`` passes its lock's descriptor to its learner: the same open file, so the same lock.
    Another folder's lock (a learner host's robots are subfolders) is taken as ever."""
    held = FolderLock(tmp_path, "manami up").acquire()
    inherited = os.dup(held.descriptor)  # what the child's descriptor is: the same open file
    monkeypatch.setenv(INHERITED_FD, str(inherited))
    child = FolderLock(tmp_path, "manami run learner").acquire()
    assert child.descriptor == inherited
    assert INHERITED_FD not in os.environ  # taken once: closed, its number may be another file's
    child.release()  # the child's end leaves the launcher's lock held and its holder named
    with pytest.raises(FolderInUse, match="`x`"):
        with FolderLock(tmp_path / "r1", "x"):  # another folder: its own lock, taken
            FolderLock(tmp_path / "r1", "y").acquire()
    with pytest.raises(FolderInUse, match=f"pid {os.getpid()}, `manami up`"):
        FolderLock(tmp_path, "manami run learner").acquire()
    held.release()


def test_a_second_store_on_a_folder_in_use_touches_nothing(tmp_path: Path) -> None:
    run_offline_session("frac", steps=3, seed=0, data_dir=tmp_path)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.name != LOCK_FILE}
    store = SessionStore(tmp_path, "frac")
    learner, restored = store.open(FracQLearning(seed=0))
    assert restored and learner.step == 3
    with pytest.raises(FolderInUse, match=str(tmp_path)):
        SessionStore(tmp_path, "frac").open(FracQLearning(seed=0))
    with pytest.raises(FolderInUse):
        run_offline_session("frac", steps=3, seed=0, data_dir=tmp_path)
    store.close()
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.name != LOCK_FILE} == before


@pytest.mark.parametrize(
    ("argv", "command"),
    [
        (["/x/.venv/bin/manami", "up", "--data", "d", "--set", "web.token=secret"], "manami up"),
        (["/x/services/cli.py", "run", "learner", "--set", "learner.steps=3"], "manami run learner"),
        (["/x/services/learner/__main__.py", "--connect", "tcp/h:7447"], "python -m services.learner"),
    ],
)
def test_the_lock_names_the_command_and_never_its_arguments(
    monkeypatch: pytest.MonkeyPatch, argv: list[str], command: str
) -> None:
    monkeypatch.setattr("sys.argv", argv)
    assert this_command() == command
