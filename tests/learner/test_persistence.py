"""The learner's state survives a restart exactly; bad files are refused and kept."""

import json
from pathlib import Path

import numpy as np
import pytest

from protocol.catalogue import load_catalogue, parse_catalogue
from services.learner import CheckpointError, Checkpointer, FracQLearning, QLearning, load_learner, save_learner
from services.learner.step import settle_step
from services.participant import SimulatedPerson


def _run(learner, person, steps):
    for _ in range(steps):
        choice = learner.choose(learner.state)
        response = person.respond(choice.action)
        settle_step(learner, choice, response.talk_seconds, response.distance_cm, response.emotion)


@pytest.mark.parametrize("kind", [FracQLearning, QLearning], ids=["frac", "q"])
def test_restored_learner_makes_the_same_choices(tmp_path, kind):
    catalogue = load_catalogue()
    original = kind(seed=9)
    person = SimulatedPerson(catalogue, seed=10)
    _run(original, person, 57)
    path = tmp_path / "learner.json"
    save_learner(original, path)
    restored = load_learner(path)
    assert restored.step == 57 and restored.state == original.state
    assert restored.penalty_count == original.penalty_count and restored.tau == original.tau
    np.testing.assert_array_equal(restored.q, original.q)
    # both continue against identical people: every choice and every table matches
    twin_a, twin_b = SimulatedPerson(catalogue, seed=99), SimulatedPerson(catalogue, seed=99)
    for _ in range(200):
        a, b = original.choose(original.state), restored.choose(restored.state)
        assert a == b
        ra, rb = twin_a.respond(a.action), twin_b.respond(b.action)
        settle_step(original, a, ra.talk_seconds, ra.distance_cm, ra.emotion)
        settle_step(restored, b, rb.talk_seconds, rb.distance_cm, rb.emotion)
    np.testing.assert_array_equal(restored.q, original.q)


def test_checkpointer_resumes_from_the_file(tmp_path):
    checkpointer = Checkpointer(tmp_path / "state" / "learner.json", durable=True)
    learner, restored = checkpointer.open(FracQLearning(seed=1))
    assert not restored and checkpointer.path.exists()
    _run(learner, SimulatedPerson(learner.catalogue, seed=2), 5)
    checkpointer.save(learner)
    again, restored = Checkpointer(checkpointer.path).open(FracQLearning(seed=123))
    assert restored and again.step == 5
    np.testing.assert_array_equal(again.q, learner.q)


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"", "not a manami learner state"),
        (b'{"format": "manami-learner-checkpoint", "version": 1, "algo', "not a manami learner state"),
        (b'{"hello": "world"}', "not a manami learner state"),
        (b"\x00\x01\x02", "not a manami learner state"),
    ],
    ids=["empty", "torn", "foreign-json", "binary"],
)
def test_damaged_or_foreign_files_are_refused_and_kept(tmp_path, content, message):
    path = tmp_path / "learner.json"
    path.write_bytes(content)
    with pytest.raises(CheckpointError, match=message) as error:
        Checkpointer(path).open(FracQLearning(seed=0))
    assert str(path) in str(error.value)
    assert path.read_bytes() == content  # never overwritten


def test_another_algorithms_state_is_refused(tmp_path):
    path = tmp_path / "learner.json"
    save_learner(QLearning(seed=0), path)
    before = path.read_bytes()
    with pytest.raises(CheckpointError, match="holds a 'q' learner, not 'frac'"):
        Checkpointer(path).open(FracQLearning(seed=0))
    assert path.read_bytes() == before


def test_another_catalogues_state_is_refused(tmp_path):
    path = tmp_path / "learner.json"
    save_learner(FracQLearning(seed=0), path)
    text = Path(load_catalogue().source).read_text().replace("joke_owl", "joke_owl2")
    other = parse_catalogue(text, source="other.toml")
    with pytest.raises(CheckpointError, match="another action catalogue"):
        load_learner(path, catalogue=other)


def test_tampered_table_shape_is_refused(tmp_path):
    path = tmp_path / "learner.json"
    save_learner(FracQLearning(seed=0), path)
    data = json.loads(path.read_text())
    data["q"] = data["q"][:3]
    path.write_text(json.dumps(data))
    with pytest.raises(CheckpointError, match="Q-table is not 4 x 5"):
        load_learner(path)


def test_save_leaves_no_temporary_files(tmp_path):
    learner = FracQLearning(seed=0)
    for _ in range(3):
        save_learner(learner, tmp_path / "learner.json")
    assert [p.name for p in tmp_path.iterdir()] == ["learner.json"]


def test_opening_deletes_the_unfinished_saves_a_crash_left(tmp_path):
    """A process killed inside ``write_atomic`` (after mkstemp, before the rename) leaves a
    temporary file; the next start deletes it and keeps the state that was committed."""
    checkpointer = Checkpointer(tmp_path / "learner.json")
    learner, _ = checkpointer.open(FracQLearning(seed=1))
    _run(learner, SimulatedPerson(learner.catalogue, seed=2), 3)
    checkpointer.save(learner)
    leftovers = [tmp_path / ".learner.json.k1ll3d.tmp", tmp_path / ".learner.json.x.tmp"]
    leftovers[0].write_bytes((tmp_path / "learner.json").read_bytes()[:100])
    leftovers[1].write_bytes(b"")
    (tmp_path / ".other.json.a.tmp").write_bytes(b"not ours")
    again, restored = Checkpointer(tmp_path / "learner.json").open(FracQLearning(seed=9))
    assert restored and again.step == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == [".other.json.a.tmp", "learner.json"]
