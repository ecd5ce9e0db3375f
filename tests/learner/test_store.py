"""A session folder stays whole through a crash at any point of a step."""

import os

import numpy as np
import pytest

from services.learner.algorithms import FracQLearning
from services.learner.persistence import CheckpointError, load_learner
from services.learner.step import settle_step
from protocol.steplog import read_steps
from services.learner.store import SessionStore
from services.participant.person import SimulatedPerson
from services.testing import not_private, umask


def steps(store, learner, n, person, defer=False):
    for _ in range(n):
        choice = learner.choose(learner.state)
        r = person.respond(choice.action)
        store.commit(learner, settle_step(learner, choice, r.talk_seconds, r.distance_cm, r.emotion), defer=defer)


def logged(store):
    return [r.step for r in read_steps(store.log_path)]


@pytest.fixture
def session(tmp_path):
    store = SessionStore(tmp_path, "frac", durable=False)
    learner, restored = store.open(FracQLearning(seed=4))
    assert not restored
    steps(store, learner, 6, SimulatedPerson(learner.catalogue, seed=5))
    store.close()
    return tmp_path, learner


def test_clean_restart(session):
    folder, before = session
    store = SessionStore(folder, "frac")
    learner, restored = store.open(FracQLearning(seed=4))
    assert restored and learner.step == 6 and store.recovered_records == 0
    np.testing.assert_array_equal(learner.q, before.q)
    store.close()


@pytest.mark.parametrize("torn", [b"", b'{"type":"step","rob'], ids=["lost-append", "torn-append"])
def test_crash_between_save_and_log_append(session, torn):
    folder, _ = session
    log_path = folder / "steps-frac.jsonl"
    lines = log_path.read_bytes().splitlines(keepends=True)
    log_path.write_bytes(b"".join(lines[:-1]) + torn)  # the state holds step 6, the log does not
    store = SessionStore(folder, "frac")
    learner, _ = store.open(FracQLearning(seed=4))
    assert store.recovered_records == 1 and store.repaired_bytes == len(torn)
    assert logged(store) == [1, 2, 3, 4, 5, 6]
    assert log_path.read_bytes().splitlines(keepends=True) == lines
    store.close()


def _log_ahead(tmp_path):
    """Three steps saved, four more only logged (a run that saved sparsely, killed)."""
    store = SessionStore(tmp_path, "frac", durable=False)
    learner, _ = store.open(FracQLearning(seed=4))
    person = SimulatedPerson(learner.catalogue, seed=5)
    steps(store, learner, 3, person)
    for _ in range(4):
        choice = learner.choose(learner.state)
        r = person.respond(choice.action)
        store.commit(learner, settle_step(learner, choice, r.talk_seconds, r.distance_cm, r.emotion), save=False)
    store.close()
    return learner


def test_log_ahead_of_the_state_is_replayed_onto_it(tmp_path):
    ran = _log_ahead(tmp_path)
    store = SessionStore(tmp_path, "frac")
    learner, _ = store.open(FracQLearning(seed=4))
    assert store.replayed_records == 4 and store.set_aside_path is None
    assert learner.step == 7 and logged(store) == list(range(1, 8))
    np.testing.assert_array_equal(learner.q, ran.q)
    assert learner.rng.getstate() == ran.rng.getstate() and learner.tau == ran.tau
    store.close()
    with SessionStore(tmp_path, "frac") as again:  # and the caught-up state was saved
        assert again.open(FracQLearning(seed=4))[0].step == 7 and again.replayed_records == 0


def test_log_ahead_that_does_not_replay_is_set_aside_not_lost(tmp_path):
    _log_ahead(tmp_path)
    log_path = tmp_path / "steps-frac.jsonl"
    lines = log_path.read_bytes().splitlines(keepends=True)
    assert b'"forgot":false' in lines[4]
    lines[4] = lines[4].replace(b'"forgot":false', b'"forgot":true')  # step 5 no longer follows the rules
    log_path.write_bytes(b"".join(lines))
    with umask(0o022):
        store = SessionStore(tmp_path, "frac")
        learner, _ = store.open(FracQLearning(seed=4))
    assert learner.step == 3 and logged(store) == [1, 2, 3]
    assert [r.step for r in read_steps(store.set_aside_path)] == [4, 5, 6, 7]
    assert not_private(store.set_aside_path, log_path) == []  # the set-aside copy and the shortened log
    store.close()


def test_a_log_missing_steps_is_refused(session):
    folder, _ = session
    log_path = folder / "steps-frac.jsonl"
    lines = log_path.read_bytes().splitlines(keepends=True)
    log_path.write_bytes(b"".join(lines[:3]))
    with pytest.raises(CheckpointError, match="ends at step 3 but the learner state .* is at step 6"):
        SessionStore(folder, "frac").open(FracQLearning(seed=4))
    assert log_path.read_bytes() == b"".join(lines[:3])


@pytest.mark.parametrize("left", [b"", b'{"format":"manami-learner-checkpoint","vers'], ids=["empty", "torn"])
def test_a_state_a_power_cut_left_unreadable_is_rebuilt_from_the_log(session, left):
    folder, before = session
    state = folder / "learner-frac.json"
    state.write_bytes(left)  # the state is written without an fsync: after a power cut it may be this
    store = SessionStore(folder, "frac")
    learner, restored = store.open(FracQLearning(seed=4))  # the seed the session was made with
    assert restored and learner.step == 6 and store.replayed_records == 6
    np.testing.assert_array_equal(learner.q, before.q)
    assert learner.rng.getstate() == before.rng.getstate() and learner.tau == before.tau
    assert [p.read_bytes() for p in folder.glob("learner-frac.json.damaged-*")] == [left]
    assert not_private(*folder.glob("learner-frac.json*")) == []  # the set-aside state and the rebuilt one
    assert logged(store) == [1, 2, 3, 4, 5, 6]
    store.close()


def test_an_unreadable_state_whose_log_does_not_replay_is_left_alone(session):
    folder, _ = session
    state = folder / "learner-frac.json"
    state.write_bytes(b"")
    with pytest.raises(CheckpointError, match="does not replay onto a fresh learner"):
        SessionStore(folder, "frac").open(FracQLearning(seed=5))  # another seed: the log is not its
    assert state.read_bytes() == b"" and not list(folder.glob("*.damaged-*"))


def test_a_durable_step_costs_one_fsync_the_logs(tmp_path, monkeypatch):
    store = SessionStore(tmp_path, "frac", durable=True)
    learner, _ = store.open(FracQLearning(seed=4))
    person = SimulatedPerson(learner.catalogue, seed=5)
    synced: list[str] = []
    real_fsync = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: (synced.append(os.readlink(f"/proc/self/fd/{fd}")), real_fsync(fd)))
    steps(store, learner, 3, person)
    store.close()
    assert synced == [str(store.log_path)] * 3


def saved_step(store: SessionStore) -> int:
    return load_learner(store.checkpointer.path).step


def test_the_state_is_saved_at_most_once_a_checkpoint_interval_and_on_close(tmp_path):
    times = iter([0.0, 0.5, 0.99, 1.0, 1.2, 5.0])  # the clock at each commit, then at close
    store = SessionStore(tmp_path, "frac", checkpoint_seconds=1.0, clock=lambda: next(times))
    learner, _ = store.open(FracQLearning(seed=4))
    person = SimulatedPerson(learner.catalogue, seed=5)
    saved = []
    for _ in range(5):
        steps(store, learner, 1, person)
        saved.append(saved_step(store))
    # steps 1 (the first) and 4 (1.0 s after it) were saved; the log has every step
    assert saved == [1, 1, 1, 4, 4] and logged(store) == [1, 2, 3, 4, 5]
    store.close()
    assert saved_step(store) == 5


def test_a_deferred_checkpoint_is_written_by_save_due_with_the_committed_steps_state(tmp_path):
    times = iter([0.0, 0.01, 0.5, 1.01, 1.02])  # the clock at each commit and each checkpoint written
    store = SessionStore(tmp_path, "frac", checkpoint_seconds=1.0, clock=lambda: next(times))
    learner, _ = store.open(FracQLearning(seed=4))
    person = SimulatedPerson(learner.catalogue, seed=5)
    saved, states = [], []
    for _ in range(3):
        steps(store, learner, 1, person, defer=True)
        states.append(learner.to_state())
        saved.append(store.checkpointer.path.exists() and saved_step(store))
        learner.choose(learner.state)  # the next step has begun before the checkpoint is written
        store.save_due()
        saved.append(saved_step(store))
    # commits 1 (the first) and 3 (1.0 s after the first checkpoint) were due: written by save_due, not commit
    assert saved == [False, 1, 1, 1, 1, 3] and logged(store) == [1, 2, 3]
    assert load_learner(store.checkpointer.path).to_state() == states[2]
    store.close()
    assert saved_step(store) == 3


def test_a_close_whose_last_save_fails_still_closes_the_log(tmp_path):
    store = SessionStore(tmp_path, "frac", checkpoint_seconds=3600.0)
    learner, _ = store.open(FracQLearning(seed=4))
    steps(store, learner, 2, SimulatedPerson(learner.catalogue, seed=5))  # step 2 not saved yet
    store.checkpointer.path.unlink()
    (store.checkpointer.path / "in-the-way").mkdir(parents=True)  # a rename cannot replace it
    with pytest.raises(IsADirectoryError):
        store.close()
    assert store.steplog is None and logged(store) == [1, 2]


def test_a_crash_between_checkpoints_resumes_exactly_from_the_log(tmp_path):
    store = SessionStore(tmp_path, "frac", checkpoint_seconds=3600.0)
    learner, _ = store.open(FracQLearning(seed=4))
    steps(store, learner, 7, SimulatedPerson(learner.catalogue, seed=5))
    assert saved_step(store) == 1 and logged(store) == list(range(1, 8))
    # the process dies here: its files are closed, the state is not saved again
    store.steplog.close()
    store.lock.drop()
    # the next start replays steps 2-7 onto the saved step 1
    again = SessionStore(tmp_path, "frac")
    resumed, restored = again.open(FracQLearning(seed=4))
    assert restored and again.replayed_records == 6
    assert resumed.to_state() == learner.to_state()
    again.close()


def test_the_state_saved_later_is_the_committed_steps_not_the_learners_next(tmp_path):
    store = SessionStore(tmp_path, "frac", checkpoint_seconds=3600.0)
    learner, _ = store.open(FracQLearning(seed=4))
    steps(store, learner, 2, SimulatedPerson(learner.catalogue, seed=5))
    committed = learner.to_state()
    learner.choose(learner.state)  # the next step has begun (its draw made) when the learner stops
    store.close()
    assert load_learner(store.checkpointer.path).to_state() == committed
