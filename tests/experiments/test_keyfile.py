"""The experimenter's key file (issue 22, part 2): what ties a pseudonym to a child, kept outside the
study folder, 0600 whatever the umask, written so that nothing saved in it is lost, and refused where
it cannot be used (inside the study, not a key file, another study's) before anything is written.
Export and erase with it: tests/experiments/test_erasure.py."""

from __future__ import annotations

import io
import json
import stat
import threading
from pathlib import Path

import pytest

from services.cli import main
from services.experiments.keyfile import ABOUT, KeyFile
from services.testing import not_private, umask

ADDED = "2026-12-20T23:10:00Z"


@pytest.fixture(autouse=True)
def fixed_time(monkeypatch) -> None:
    monkeypatch.setattr("services.experiments.keyfile._now", lambda: ADDED)


def manami(capsys, *args: str) -> tuple[int, str, str]:
    """``manami ARGS`` in this process under umask 022: exit code, stdout, stderr."""
    with umask(0o022):
        code = main(list(args))
    out = capsys.readouterr()
    return code, out.out, out.err


def mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_participants_add_writes_the_note_to_a_private_key_file_outside_the_study(tmp_path, capsys, monkeypatch):
    study, keys = tmp_path / "study", tmp_path / "keys" / "study-keys.json"
    keys.parent.mkdir()
    code, said, _ = manami(
        capsys, "participants", "add", "--study", str(study), "--key-file", str(keys), "--note", "Aiko T., class 2"
    )
    assert code == 0
    first = said.split(":")[0]
    assert said.splitlines()[-1] == f"{first}: note written to the key file {keys}"
    # --note -: from standard input, so the note is in no shell history
    monkeypatch.setattr("sys.stdin", io.StringIO("Ken S., the quiet one\n"))
    code, said, _ = manami(
        capsys, "participants", "add", "--study", str(study), "--id", "S08", "--key-file", str(keys), "--note", "-"
    )
    assert code == 0 and "Aiko" not in said and "Ken" not in said  # the terminal is no key file
    assert json.loads(keys.read_text()) == {
        "about": ABOUT,
        "study": str(study.resolve()),
        "participants": {
            first: {"added": ADDED, "note": "Aiko T., class 2"},
            "S08": {"added": ADDED, "note": "Ken S., the quiet one"},
        },
    }
    assert mode(keys) == 0o600 and mode(keys.parent) == 0o755  # the folder is the experimenter's: left as it is
    assert not_private(study) == [] and sorted(p.name for p in study.iterdir()) == sorted([first, "S08"])
    assert not any(b"Aiko" in p.read_bytes() for p in study.rglob("*") if p.is_file())
    code, said, _ = manami(capsys, "participants", "key", "S08", "--study", str(study), "--key-file", str(keys))
    assert (code, said) == (0, f"S08: added: {ADDED}, note: Ken S., the quiet one\n")


def test_a_note_is_replaced_only_when_asked_and_the_rest_of_the_file_is_kept(tmp_path, capsys):
    study, keys = tmp_path / "study", tmp_path / "keys.json"
    manami(capsys, "participants", "add", "--study", str(study), "--id", "S01", "--key-file", str(keys), "--note", "a")
    manami(capsys, "participants", "add", "--study", str(study), "--id", "S02", "--key-file", str(keys), "--note", "b")
    # what the experimenter added by hand, to the file and to an entry, is theirs
    content = json.loads(keys.read_text())
    content["consent form"] = "cabinet 3"
    content["participants"]["S01"]["parent"] = "Tanaka-san"
    keys.write_text(json.dumps(content))
    before = keys.read_bytes()
    key = ("participants", "key", "S01", "--study", str(study), "--key-file", str(keys))
    code, _, err = manami(capsys, *key, "--note", "c")
    assert code == 2 and "has a note of S01 already; pass --replace" in err and keys.read_bytes() == before
    assert manami(capsys, *key, "--note", "c", "--replace")[0] == 0
    assert json.loads(keys.read_text()) == {
        "about": ABOUT,
        "study": str(study.resolve()),
        "participants": {
            "S01": {"added": ADDED, "note": "c", "parent": "Tanaka-san"},
            "S02": {"added": ADDED, "note": "b"},
        },
        "consent form": "cabinet 3",
    }
    code, said, _ = manami(capsys, *key, "--forget")
    assert code == 0 and said == f"S01: entry removed from the key file {keys}\n"
    assert list(json.loads(keys.read_text())["participants"]) == ["S02"]
    assert mode(keys) == 0o600


def test_a_key_file_others_can_read_is_made_private(tmp_path, capsys):
    study, keys = tmp_path / "study", tmp_path / "keys.json"
    manami(capsys, "participants", "add", "--study", str(study), "--id", "S01")
    keys.write_text(json.dumps({"study": str(study.resolve()), "participants": {}}))
    keys.chmod(0o644)
    code, said, _ = manami(
        capsys, "participants", "key", "S01", "--study", str(study), "--key-file", str(keys), "--note", "n"
    )
    assert (
        code == 0 and said == f"S01: note written to the key file {keys} (it was 0644, readable by others: made 0600)\n"
    )
    assert mode(keys) == 0o600


def test_writers_at_once_lose_no_entry(tmp_path):
    study, path = tmp_path / "study", tmp_path / "keys.json"
    study.mkdir()
    ids = [f"S{n:02d}" for n in range(1, 17)]
    with umask(0o022):
        threads = [threading.Thread(target=KeyFile(path, study).set_note, args=(p, f"child {p}")) for p in ids]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
    assert {p: e["note"] for p, e in json.loads(path.read_text())["participants"].items()} == {
        p: f"child {p}" for p in ids
    }
    assert mode(path) == 0o600 and [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")] == []


def inside(tmp_path: Path) -> list[Path]:
    study = tmp_path / "study"
    (tmp_path / "link").symlink_to(study / "keys.json")  # a link outside, to a file inside
    return [study / "keys.json", study / "P01" / "keys.json", study, tmp_path / "link"]


@pytest.mark.parametrize("which", range(4))
def test_a_key_file_in_the_study_folder_is_refused_in_one_line(tmp_path, capsys, which):
    study = tmp_path / "study"
    study.mkdir()
    path = inside(tmp_path)[which]
    for command in (
        ("participants", "add", "--study", str(study), "--key-file", str(path), "--note", "x"),
        ("participants", "key", "P01", "--study", str(study), "--key-file", str(path)),
        ("erase", "P01", "--study", str(study), "--key-file", str(path), "--yes"),
        ("export", "P01", "--study", str(study), "--key-file", str(path), "--out", str(tmp_path / "P01.zip")),
        ("retention", "--study", str(study), "--key-file", str(path), "--older-than", "1d", "--yes"),
    ):
        code, said, err = manami(capsys, *command)
        assert (code, said) == (2, ""), command
        assert err == (
            f"manami {command[0]}: key file {path} is inside the study folder {study}: keep it outside "
            "(the study folder names nobody and can be shown as it is)\n"
        )
    assert list(study.iterdir()) == []  # nobody was added


def another_study(tmp_path: Path) -> str:
    return json.dumps({"study": str(tmp_path / "other"), "participants": {}})


@pytest.mark.parametrize(
    ("content", "says"),
    [
        ("{not json", "is not JSON (Expecting property name"),
        ("[]", "is not a manami key file"),
        ('{"study": "/x", "participants": []}', "is not a manami key file"),
        ('{"participants": {}}', "is not a manami key file"),
        ('{"study": "/x", "participants": {"S01": "a name"}}', "is not a manami key file"),
        (another_study, "is the key file of the study"),
    ],
)
def test_a_file_that_is_not_the_study_s_key_file_is_refused_and_left_as_it_is(tmp_path, capsys, content, says):
    study, keys = tmp_path / "study", tmp_path / "keys.json"
    text = content(tmp_path) if callable(content) else content
    keys.write_text(text)
    code, said, err = manami(
        capsys, "participants", "add", "--study", str(study), "--key-file", str(keys), "--note", "n"
    )
    assert (code, said) == (2, "") and len(err.splitlines()) == 1 and str(keys) in err and says in err, err
    assert keys.read_text() == text and not study.exists()  # nothing written, nobody added


@pytest.mark.parametrize(
    ("more", "says"),
    [
        (("--note", "x"), "--key-file and --note go together"),
        (("--key-file", "K"), "--key-file and --note go together"),
        (("--key-file", "K", "--note", " "), "--note is empty"),
        (("--key-file", "missing/K", "--note", "x"), "its folder"),
    ],
)
def test_participants_add_refuses_a_key_file_without_a_note_and_the_like(tmp_path, capsys, more, says):
    study = tmp_path / "study"
    more = tuple(str(tmp_path / word) if "K" in word else word for word in more)
    code, _, err = manami(capsys, "participants", "add", "--study", str(study), *more)
    assert code == 2 and len(err.splitlines()) == 1 and says in err, err
    assert not study.exists() and not (tmp_path / "K").exists()


def test_a_note_for_someone_not_in_the_study_is_refused(tmp_path, capsys):
    study, keys = tmp_path / "study", tmp_path / "keys.json"
    study.mkdir()
    code, _, err = manami(
        capsys, "participants", "key", "S05", "--study", str(study), "--key-file", str(keys), "--note", "n"
    )
    assert (code, err) == (2, f"manami participants: S05 is not in the study {study}; nothing was written\n")
    assert not keys.exists()
