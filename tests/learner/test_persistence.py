"""The learner's state survives a restart exactly; bad files are refused and kept."""

import json
from pathlib import Path

import numpy as np
import pytest

from protocol.catalogue import load_catalogue, parse_catalogue
from services.learner.algorithms import ALGORITHMS, FracQLearning, QLearning, make_learner
from services.learner.params import LearnerParams
from services.learner.persistence import CheckpointError, Checkpointer, load_learner, save_learner
from services.learner.step import settle_step
from services.participant.person import SimulatedPerson


def _run(learner, person, steps):
    for _ in range(steps):
        choice = learner.choose(learner.state)
        response = person.respond(choice.action)
        settle_step(learner, choice, response.talk_seconds, response.distance_cm, response.emotion)


@pytest.mark.parametrize("algorithm", list(ALGORITHMS))
def test_restored_learner_makes_the_same_choices(tmp_path, algorithm):
    catalogue = load_catalogue()
    original = make_learner(algorithm, seed=9)
    person = SimulatedPerson(catalogue, seed=10)
    _run(original, person, 57)
    path = tmp_path / "learner.json"
    save_learner(original, path)
    restored = load_learner(path)
    assert type(restored) is type(original)
    assert restored.step == 57 and restored.state == original.state
    assert restored.to_state() == original.to_state()
    # both continue against identical people: every choice and every table matches
    twin_a, twin_b = SimulatedPerson(catalogue, seed=99), SimulatedPerson(catalogue, seed=99)
    for _ in range(200):
        a, b = original.choose(original.state), restored.choose(restored.state)
        assert a == b
        ra, rb = twin_a.respond(a.action), twin_b.respond(b.action)
        settle_step(original, a, ra.talk_seconds, ra.distance_cm, ra.emotion)
        settle_step(restored, b, rb.talk_seconds, rb.distance_cm, rb.emotion)
    assert restored.to_state() == original.to_state()


def test_checkpointer_resumes_from_the_file(tmp_path):
    checkpointer = Checkpointer(tmp_path / "state" / "learner.json", durable=True)
    learner, restored = checkpointer.open(FracQLearning(seed=1))
    assert not restored and checkpointer.path.exists()
    _run(learner, SimulatedPerson(learner.catalogue, seed=2), 5)
    checkpointer.save(learner)
    again, restored = Checkpointer(checkpointer.path).open(FracQLearning(seed=1))
    assert restored and again.step == 5
    np.testing.assert_array_equal(again.q, learner.q)


@pytest.mark.parametrize(
    ("fresh", "message"),
    [
        (dict(seed=123), r"learner.seed is 123 here, 1 in the checkpoint .*learner.json"),
        (
            dict(params=LearnerParams(alpha=0.5)),
            r"learner.params.alpha is 0.5 here, 0.9 in the checkpoint .*learner.json",
        ),
        (
            dict(seed=2, params=LearnerParams(t_f=3, c_m=7.0)),
            r"learner.seed is 2 here, 1 .*; learner.params.t_f is 3 here, 10 .*; learner.params.c_m is 7.0 here, 15.0 ",
        ),
    ],
    ids=["seed", "alpha", "three"],
)
def test_a_resume_with_other_settings_is_refused_naming_each_difference(tmp_path, fresh, message):
    path = tmp_path / "learner.json"
    learner, _ = Checkpointer(path).open(FracQLearning(seed=1))
    _run(learner, SimulatedPerson(learner.catalogue, seed=2), 4)
    Checkpointer(path).save(learner)
    before = path.read_bytes()
    with pytest.raises(CheckpointError, match=message) as error:
        Checkpointer(path).open(FracQLearning(**fresh))
    assert "--set learner.resume=override" in str(error.value)
    assert path.read_bytes() == before
    # override: resumes with the checkpoint's own seed and parameters, exactly where it was
    again, restored = Checkpointer(path).open(FracQLearning(**fresh), resume="override")
    assert restored and again.to_state() == learner.to_state()


def test_a_first_format_checkpoint_is_still_read(tmp_path):
    """Version 1 (FRAC and Q only, the fields at the top level) resumes as it was saved."""
    learner = FracQLearning(seed=4)
    _run(learner, SimulatedPerson(learner.catalogue, seed=5), 12)
    state = learner.to_state()
    version, internal, gauss = learner.rng.getstate()
    old = {
        "format": "manami-learner-checkpoint",
        "version": 1,
        "algorithm": "frac",
        "catalogue": learner.catalogue.digest(),
        "params": {"alpha": 0.9},
        "seed": 4,
        "q": state.tables["q"],
        "tau": state.tables["tau"],
        "penalty_count": learner.penalty_count,
        "state": learner.state,
        "step": 12,
        "rng": [version, list(internal), gauss],
        "saved_at": 1.0,
    }
    path = tmp_path / "learner.json"
    path.write_text(json.dumps(old))
    restored, was_restored = Checkpointer(path).open(FracQLearning(seed=4))
    assert was_restored and restored.to_state() == state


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
    data["learner"]["tables"]["q"] = data["learner"]["tables"]["q"][:3]
    path.write_text(json.dumps(data))
    with pytest.raises(CheckpointError, match="Q-table is not 4 x 5"):
        load_learner(path)


def test_save_leaves_no_temporary_files(tmp_path):
    learner = FracQLearning(seed=0)
    for _ in range(3):
        save_learner(learner, tmp_path / "learner.json")
    assert [p.name for p in tmp_path.iterdir()] == ["learner.json"]


def test_opening_deletes_the_unfinished_saves_a_crash_left(tmp_path):
    """A process killed inside ``write_private`` (after mkstemp, before the rename) leaves a
    temporary file; the next start deletes it and keeps the state that was committed."""
    checkpointer = Checkpointer(tmp_path / "learner.json")
    learner, _ = checkpointer.open(FracQLearning(seed=1))
    _run(learner, SimulatedPerson(learner.catalogue, seed=2), 3)
    checkpointer.save(learner)
    leftovers = [tmp_path / ".learner.json.k1ll3d.tmp", tmp_path / ".learner.json.x.tmp"]
    leftovers[0].write_bytes((tmp_path / "learner.json").read_bytes()[:100])
    leftovers[1].write_bytes(b"")
    (tmp_path / ".other.json.a.tmp").write_bytes(b"not ours")
    again, restored = Checkpointer(tmp_path / "learner.json").open(FracQLearning(seed=1))
    assert restored and again.step == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == [".other.json.a.tmp", "learner.json"]
