"""Pseudonyms for the children of a study, the check of an experimenter's own ids, and the warning
for a marker that looks like personal data (issue 22, part 2)."""

from __future__ import annotations

import json
import random

import pytest

from services.cli import main
from services.common.personal_data import looks_like_name, marker_warning, personal_data_hints
from services.experiments.pseudonyms import PSEUDONYM, new_pseudonym
from services.experiments.study import add_participant, load_added, order_for
from services.testing import not_private, umask


def test_pseudonyms_alternate_the_orders_and_keep_the_numbering_rule() -> None:
    made: list[str] = []
    for _ in range(6):
        made.append(new_pseudonym(made, [order_for(p) for p in made], random.Random(len(made))))
    assert all(PSEUDONYM.match(p) for p in made), made
    # the last digit is the participant number: odd meets A first, even B first
    assert [order_for(p) for p in made] == ["AB", "BA"] * 3
    assert [int(p[-1]) % 2 for p in made] == [1, 0] * 3
    assert all(looks_like_name(p) is None for p in made)  # no vowels: no word spelled by chance


def test_a_pseudonym_taken_already_is_not_given_again() -> None:
    first = new_pseudonym([], [], random.Random(7))
    again = new_pseudonym([first], [], random.Random(7))  # the same draws: the first one is skipped
    assert again != first and PSEUDONYM.match(again)


def test_the_order_the_study_has_fewer_of_comes_next() -> None:
    assert order_for(new_pseudonym([], ["AB", "AB", "BA"], random.Random(1))) == "BA"
    assert order_for(new_pseudonym([], ["BA"], random.Random(1))) == "AB"


@pytest.mark.parametrize(
    ("participant", "word"),
    [
        ("Aiko", "Aiko"),
        ("tanaka3", "tanaka"),
        ("child_03", "child"),  # a code made of a word: --allow-id
        ("P01", None),
        ("S-07", None),
        ("P-7KQ3", None),
        ("KQX3", None),  # three letters, no vowel: not pronounceable
    ],
)
def test_an_id_with_a_pronounceable_word_looks_like_a_name(participant, word) -> None:
    assert looks_like_name(participant) == word


@pytest.mark.parametrize(
    ("note", "hints"),
    [
        ("child's name: Aiko T., age 4", ["a name", "an age"]),
        ("she is 5 years old", ["an age"]),
        ("born 2021-03-04", ["a date"]),
        ("mum: +81 90 1234 5678", ["a contact"]),
        ("call 090 1234 5678 after", ["a contact"]),
        ("picked up from the kindergarten early", ["a school"]),
        ("she laughed at the owl joke", []),
        ("looked away at step 3", []),
    ],
)
def test_a_marker_is_checked_for_personal_data(note, hints) -> None:
    assert personal_data_hints(note) == hints
    assert (marker_warning(note) is None) == (not hints)


def test_participants_add_makes_private_pseudonyms_that_experiment_status_lists(tmp_path, capsys) -> None:
    study = tmp_path / "study"
    with umask(0o022):
        for _ in range(3):
            assert main(["participants", "add", "--study", str(study)]) == 0
    out = [line for line in capsys.readouterr().out.splitlines() if "added to" in line]  # and a consent line each
    made = [line.split(":")[0] for line in out]
    assert [order_for(p) for p in made] == ["AB", "BA", "AB"] and all(PSEUDONYM.match(p) for p in made)
    assert out[0] == (
        f"{made[0]}: added to {study}, order AB; run it with `manami experiment run {made[0]} --study {study}`"
    )
    saved = json.loads((study / made[1] / "participant.json").read_text())
    assert (saved["participant"], saved["order"], saved["pseudonym"]) == (made[1], "BA", True)
    assert not_private(study) == []
    assert main(["experiment", "status", "--study", str(study)]) == 0
    status = capsys.readouterr().out
    for participant in made:
        assert any(line.startswith(participant) and "not run yet" in line for line in status.splitlines()), status


def test_an_id_that_looks_like_a_name_is_refused_unless_allowed(tmp_path, capsys) -> None:
    study = str(tmp_path / "study")
    assert main(["participants", "add", "--study", study, "--id", "Aiko"]) == 2
    assert capsys.readouterr().err == (
        "manami participants: participant id 'Aiko' looks like a name ('Aiko'): use a pseudonym (`manami "
        "participants add --study DIR` makes one, e.g. P-7KQ3), or pass --allow-id if the id is a code that "
        "says nothing about the child\n"
    )
    assert main(["experiment", "run", "Tanaka3", "--study", study, "--simulated", "--steps", "2"]) == 2
    assert "participant id 'Tanaka3' looks like a name ('Tanaka')" in capsys.readouterr().err
    assert not (tmp_path / "study" / "Tanaka3").exists()  # refused before anything was written
    # the experimenter's word that it is a code: added, with the order it asks for (no number to go by)
    assert main(["participants", "add", "--study", study, "--id", "Aiko", "--allow-id", "--order", "BA"]) == 0
    entry = load_added(study, "Aiko")
    assert entry is not None and (entry.order, entry.pseudonym) == ("BA", False)
    # once in the study it runs without --allow-id, in its order
    assert main(["experiment", "run", "Aiko", "--study", study, "--simulated", "--steps", "2"]) == 0
    assert "Aiko: order BA; part B (q) done, 2 steps, part A (frac) done, 2 steps" in capsys.readouterr().out
    with pytest.raises(ValueError, match="exists already: Aiko is in the study"):
        add_participant(study, "Aiko", allow_id=True, order="BA")
