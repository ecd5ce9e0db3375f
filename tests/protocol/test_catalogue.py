"""The action catalogue: the paper's 45 actions, and one clear error for a bad file."""

from pathlib import Path

import pytest

from protocol.catalogue import CatalogueError, Motion, default_catalogue_path, load_catalogue

PAPER_COUNTS = {"dancing": 3, "greeting": 5, "questions": 11, "onomatopoeia": 10, "jokes": 16}


def test_default_catalogue_is_the_papers():
    catalogue = load_catalogue()
    assert catalogue.categories == tuple(PAPER_COUNTS)
    assert catalogue.n_actions == 45
    assert {name: len(catalogue.actions_in[i]) for i, name in enumerate(catalogue.categories)} == PAPER_COUNTS
    dances = [catalogue.actions[i].motion for i in catalogue.actions_in[0]]
    assert dances == [Motion.WAVE_RIGHT, Motion.WAVE_LEFT, Motion.WAVE_BOTH]
    assert all(a.words.strip() for a in catalogue.actions)


def test_default_catalogue_is_deploys_packaged_file(monkeypatch):
    from deploy import packaged

    monkeypatch.delenv("MANAMI_CATALOGUE", raising=False)
    assert default_catalogue_path() == packaged("catalogue.toml")


def test_environment_variable_chooses_the_file(tmp_path, monkeypatch):
    other = tmp_path / "mine.toml"
    other.write_text(default_catalogue_path().read_text())
    monkeypatch.setenv("MANAMI_CATALOGUE", str(other))
    assert load_catalogue().source == str(other)


GOOD = Path(__file__).resolve().parents[2] / "deploy" / "catalogue.toml"


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (
            lambda t: t.replace('motion = "wave_left"', 'motion = "moonwalk"', 1),
            r"actions\[1\] \(id 'dance_wave_left'\): Invalid enum value 'moonwalk'",
        ),
        (
            lambda t: t.replace('category = "jokes"', 'category = "riddles"', 1),
            r"actions\[29\] \(id 'joke_skeleton'\): category 'riddles' is not one of",
        ),
        (
            lambda t: t.replace('id = "greet_hello"', 'id = "dance_wave_right"'),
            r"actions\[3\] \(id 'dance_wave_right'\): id repeats actions\[0\]",
        ),
        (
            lambda t: t.replace('id = "ask_hobby"', 'id = "Ask Hobby!"'),
            r"actions\[10\] \(id 'Ask Hobby!'\): Expected `str` matching regex",
        ),
        (
            lambda t: t.replace('words = "Pop! Pop pop pop!"', 'words = ""'),
            r"actions\[21\] \(id 'sound_pop'\): Expected `str` of length >= 1",
        ),
        (
            lambda t: t.replace('words = "Pop! Pop pop pop!"\n', ""),
            r"actions\[21\] \(id 'sound_pop'\): Object missing required field `words`",
        ),
        (lambda t: t.replace("version = 1", "version = 2"), "version: 2 is not supported"),
        (lambda t: t + "\n[[actions]\n", "not valid TOML"),
        (lambda t: t.replace('"jokes"]', '"jokes", "songs"]'), "categories: 'songs' has no actions"),
    ],
    ids=[
        "motion",
        "category",
        "duplicate-id",
        "id-pattern",
        "empty-words",
        "missing-words",
        "version",
        "toml-syntax",
        "empty-category",
    ],
)
def test_bad_catalogue_gets_one_clear_error(tmp_path, edit, message):
    bad = tmp_path / "bad.toml"
    bad.write_text(edit(GOOD.read_text()))
    with pytest.raises(CatalogueError, match=message) as error:
        load_catalogue(bad)
    assert str(bad) in str(error.value)


def test_missing_file_is_named(tmp_path):
    with pytest.raises(CatalogueError, match="nowhere.toml: cannot read"):
        load_catalogue(tmp_path / "nowhere.toml")


JAPANESE = GOOD.with_name("catalogue-ja.toml")


def test_the_japanese_catalogue_has_the_same_45_actions_in_japanese():
    import re

    english, japanese = load_catalogue(GOOD), load_catalogue(JAPANESE)
    assert japanese.categories == english.categories
    assert [(a.id, a.category, a.motion) for a in japanese.actions] == [
        (a.id, a.category, a.motion) for a in english.actions
    ]
    assert japanese.digest() == english.digest()  # a learner state goes on with either
    for action in japanese.actions:
        assert re.search(r"[\u3040-\u30ff\u4e00-\u9fff]", action.words), action  # kana or kanji
        assert not re.search(r"[A-Za-z]", action.words), action
    assert len({a.words for a in japanese.actions}) == 45
