"""Encryption at rest (services/experiments/encryption.py): sealing on its own, then two small studies made
by the real commands in this process under umask 022, the same two participants (the same ids, so the
same seeds) in one study in the clear and in one encrypted: analyze, figures and report give the same
bytes from both; without the key store each command fails with one line; erase destroys the key."""

from __future__ import annotations

import io
import json
import shutil
import stat
import sys
import zipfile
from pathlib import Path

import msgspec
import pytest

from services.cli import main
from services.common.private_files import write_private
from services.experiments import encryption
from services.experiments.encryption import (
    KEYS_ENV,
    MAGIC,
    EncryptionError,
    KeyStore,
    StoreFile,
    StudyDesign,
    read_bytes,
    seal,
    unseal,
    use_keys,
)
from services.experiments.questionnaire import FILE_NAME, SEALED_FILE
from services.experiments.runners import SimulatedRunner
from services.experiments.study import run_participant
from services.testing import not_private, umask

PARTICIPANTS = ("P01", "P02")


@pytest.fixture(autouse=True)
def no_key_store(monkeypatch):
    """No store but the one a test names: none from the environment, none left by a test before."""
    monkeypatch.delenv(KEYS_ENV, raising=False)
    use_keys(None)
    yield
    use_keys(None)


def new_store(path: Path, participants=("P01",)) -> tuple[KeyStore, dict[str, str]]:
    design = StudyDesign(created=0.0, encrypted=True, cipher=encryption.CIPHER, study_id="s1")
    store = KeyStore(path, StoreFile(format="manami-study-keys 1", study_id=design.study_id))
    return store, {participant: store.new_key(participant) for participant in participants}


def manami(capsys, *args: str) -> tuple[int, str, str]:
    """``manami ARGS`` in this process under umask 022: exit code, stdout, stderr."""
    with umask(0o022):
        code = main(list(args))
    out = capsys.readouterr()
    return code, out.out, out.err


# --- sealing on its own ---------------------------------------------------------------------------


@pytest.mark.parametrize("data", [b"", b"x", b'{"step":1}\n' * 5000], ids=["empty", "one byte", "55 kB"])
def test_a_sealed_file_unseals_to_what_was_sealed_and_says_whose_it_is(tmp_path, data) -> None:
    store, public = new_store(tmp_path / "keys.json", ("P01",))
    sealed = seal(public["P01"], "P01", data)
    assert sealed.startswith(MAGIC + b"P01\n")
    assert len(data) < 16 or data[:100] not in sealed  # (a byte or two may turn up by chance)
    # the header, a 32-byte ephemeral key, a 12-byte nonce, the ciphertext and its 16-byte tag
    assert len(sealed) == len(MAGIC) + 4 + 32 + 12 + len(data) + 16
    assert unseal(store.private_key("P01"), sealed, "f") == data
    assert seal(public["P01"], "P01", data) != sealed  # a fresh key agreement each time


@pytest.mark.parametrize(
    "offset", [len(MAGIC) + 1, len(MAGIC) + 4, len(MAGIC) + 4 + 32, len(MAGIC) + 4 + 44, -1], ids=lambda o: str(o)
)
def test_a_changed_byte_anywhere_is_refused_naming_the_file(tmp_path, offset) -> None:
    """The participant's id in the header, the ephemeral key, the nonce, the ciphertext, the tag."""
    store, public = new_store(tmp_path / "keys.json", ("P01",))
    sealed = bytearray(seal(public["P01"], "P01", b"interest,3\n"))
    sealed[offset] ^= 0x01
    with pytest.raises(EncryptionError, match=r"^steps\.jsonl: does not authenticate with P[0-9]{2}'s key") as caught:
        unseal(store.private_key("P01"), bytes(sealed), "steps.jsonl")
    assert "\n" not in str(caught.value)


def test_another_participant_s_key_does_not_open_a_file(tmp_path) -> None:
    store, public = new_store(tmp_path / "keys.json", ("P01", "P02"))
    sealed = seal(public["P01"], "P01", b"theirs")
    with pytest.raises(EncryptionError, match="does not authenticate with P01's key"):
        unseal(store.private_key("P02"), sealed, "f")
    with pytest.raises(EncryptionError, match=r"has no key for P03 \(erased, or another store\)$"):
        store.private_key("P03")


def test_the_key_store_is_0600_and_refused_when_others_can_read_it(tmp_path) -> None:
    with umask(0o022):
        new_store(tmp_path / "keys.json")
    assert stat.S_IMODE((tmp_path / "keys.json").stat().st_mode) == 0o600
    design = StudyDesign(created=0.0, encrypted=True, study_id="s1")
    assert list(KeyStore.load(tmp_path / "keys.json", design).content.keys) == ["P01"]
    with pytest.raises(EncryptionError, match="holds another study's keys"):
        KeyStore.load(tmp_path / "keys.json", StudyDesign(created=0.0, encrypted=True, study_id="s2"))
    (tmp_path / "keys.json").chmod(0o644)
    with pytest.raises(EncryptionError, match=r"can be read by others \(mode 0644\); chmod 600 it$"):
        KeyStore.load(tmp_path / "keys.json", design)


def test_reading_decodes_the_design_and_the_store_once_and_never_uses_a_destroyed_key(tmp_path, monkeypatch) -> None:
    study, keys = tmp_path / "study", tmp_path / "keys.json"
    with umask(0o022):
        encryption.init_study(study, encrypt=True, keys=keys)
        use_keys(keys)
        store = encryption.study_keys(study)
        for participant in ("P01", "P02"):
            public = store.new_key(participant)
            (study / participant).mkdir()
            (study / participant / "steps.jsonl").write_bytes(participant.encode())
            encryption.seal_file(study / participant / "steps.jsonl", public, participant)
    loads = {"design": 0, "store": 0}
    load_design, read_store = encryption.load_design, KeyStore.read.__func__

    def counted_design(folder):
        loads["design"] += 1
        return load_design(folder)

    def counted_store(cls, path, design):
        loads["store"] += 1
        return read_store(cls, path, design)

    monkeypatch.setattr(encryption, "load_design", counted_design)
    monkeypatch.setattr(KeyStore, "read", classmethod(counted_store))
    p01, p02 = study / "P01" / "steps.jsonl", study / "P02" / "steps.jsonl"
    assert [read_bytes(file) for file in (p01, p02, p01, p02)] == [b"P01", b"P02", b"P01", b"P02"]
    assert loads == {"design": 1, "store": 1}
    # the store's mode is checked at every read, cached or not; a chmod is a change (its ctime): read again
    keys.chmod(0o640)
    with pytest.raises(EncryptionError, match=r"can be read by others \(mode 0640\); chmod 600 it$"):
        read_bytes(p01)
    keys.chmod(0o600)
    assert read_bytes(p01) == b"P01" and loads == {"design": 1, "store": 2}
    # erased here (a store of its own, as manami erase has): the cached store does not open their file
    assert encryption.study_keys(study).destroy("P02")
    with pytest.raises(EncryptionError, match=r"has no key for P02 \(erased, or another store\)$"):
        read_bytes(p02)
    assert loads == {"design": 2, "store": 4}  # study_keys' own reads, then this one's store
    # erased by another process (the store replaced on disk, nothing said to this one): the same
    assert read_bytes(p01) == b"P01"
    content = msgspec.json.decode(keys.read_bytes())
    del content["keys"]["P01"]
    write_private(keys, msgspec.json.encode(content))
    with pytest.raises(EncryptionError, match=r"has no key for P01 \(erased, or another store\)$"):
        read_bytes(p01)
    assert loads == {"design": 2, "store": 5}


def test_without_cryptography_an_encrypted_study_names_the_experiments_extra(tmp_path, capsys, monkeypatch) -> None:
    """A participant's key pair needs cryptography; the study commands name their own extra, which
    installs it (manami certs names security: tests/deploy/test_extras.py)."""
    study, keys = tmp_path / "study", tmp_path / "keys.json"
    # as if it were not installed: an import of it, or of any of its modules, fails as a missing module
    for name in [n for n in sys.modules if n.partition(".")[0] == "cryptography"] + ["cryptography"]:
        monkeypatch.setitem(sys.modules, name, None)
    assert manami(capsys, "experiment", "init", "--study", str(study), "--encrypt", "--keys", str(keys))[0] == 0
    code, _, err = manami(capsys, "participants", "add", "--study", str(study), "--keys", str(keys), "--id", "P01")
    assert (code, err) == (
        2,
        "manami participants needs the experiments extra (cryptography is not installed):"
        " pip install 'manami[experiments]'\n",
    )


def test_init_refuses_a_store_inside_the_study_or_a_folder_with_participants(tmp_path, capsys) -> None:
    study = tmp_path / "study"
    code, _, err = manami(capsys, "experiment", "init", "--study", str(study), "--encrypt", "--keys", f"{study}/k")
    assert code == 2 and err.count("\n") == 1 and "inside the study folder" in err
    code, _, err = manami(capsys, "experiment", "init", "--study", str(study), "--encrypt")
    assert code == 2 and f"name its key store with --keys FILE or {KEYS_ENV}" in err
    assert manami(capsys, "participants", "add", "--study", str(study), "--id", "P01")[0] == 0
    code, _, err = manami(capsys, "experiment", "init", "--study", str(study), "--encrypt", "--keys", f"{tmp_path}/k")
    assert code == 2 and "holds participants already" in err and not (tmp_path / "k").exists()


# --- two small studies: in the clear and encrypted --------------------------------------------------


@pytest.fixture(scope="module")
def studies(tmp_path_factory) -> tuple[Path, Path, Path]:
    """The same study twice (plain, encrypted) and the encrypted one's key store, made by the commands."""
    root = tmp_path_factory.mktemp("encryption")
    plain, sealed, keys = root / "plain", root / "sealed", root / "keys.json"
    use_keys(None)
    with umask(0o022):
        assert main(["experiment", "init", "--study", str(plain)]) == 0
        assert main(["experiment", "init", "--study", str(sealed), "--encrypt", "--keys", str(keys)]) == 0
        for study in (plain, sealed):
            for participant in PARTICIPANTS:
                assert (
                    main(["participants", "add", "--study", str(study), "--id", participant, "--keys", str(keys)]) == 0
                )
                run = ["experiment", "run", participant, "--study", str(study), "--simulated", "--steps", "10"]
                assert main([*run, "--keys", str(keys)]) == 0
    use_keys(None)
    return plain, sealed, keys


def test_an_encrypted_study_s_participant_files_are_sealed_and_private(studies) -> None:
    plain, sealed, keys = studies
    assert json.loads((sealed / "study.json").read_text())["encrypted"] is True
    assert json.loads((plain / "study.json").read_text())["encrypted"] is False
    assert not (sealed / FILE_NAME).exists() and (plain / FILE_NAME).exists()
    for participant in PARTICIPANTS:
        files = [p for p in (sealed / participant).rglob("*") if p.is_file() and p.name != "session.lock"]
        clear = {p.name for p in files if not p.read_bytes().startswith(MAGIC + participant.encode() + b"\n")}
        assert clear == {"participant.json", "session.json"}  # what the robot needs to run them
        assert (sealed / participant / SEALED_FILE).exists() and len(files) == 7
        # the plain study's participant.json has no public_key field at all
        assert "public_key" in json.loads((sealed / participant / "participant.json").read_text())
        assert "public_key" not in json.loads((plain / participant / "participant.json").read_text())
    assert not_private(sealed) == [] and not_private(keys) == []
    assert sorted(json.loads(keys.read_text())["keys"]) == list(PARTICIPANTS)


@pytest.mark.parametrize(
    "command",
    [
        ["analyze", "--no-figure", "--study", "{study}"],
        ["figures", "--study", "{study}", "--out", "{out}"],
        ["report", "{study}", "--out", "{out}/report.html"],
        ["export", "P01", "--study", "{study}", "--out", "{out}/P01.zip"],
        ["erase", "P01", "--study", "{study}", "--yes"],
    ],
    ids=lambda c: c[0],
)
def test_without_the_key_store_each_command_fails_with_one_line_naming_it(studies, tmp_path, capsys, command):
    _, sealed, keys = studies
    args = [word.format(study=sealed, out=tmp_path) for word in command]
    code, out, err = manami(capsys, *args)
    assert (code, out) == (2, "")
    assert (
        err
        == f"manami {command[0]}: {sealed} is an encrypted study: name its key store with --keys FILE or {KEYS_ENV}\n"
    )
    # a store without one participant's key: the line names them
    store = json.loads(keys.read_text())
    del store["keys"]["P02"]
    (tmp_path / "fewer.json").write_text(json.dumps(store))
    (tmp_path / "fewer.json").chmod(0o600)
    if command[0] not in ("export", "erase"):  # those read P01's only
        code, out, err = manami(capsys, *args, "--keys", str(tmp_path / "fewer.json"))
        assert code == 2 and err.count("\n") == 1 and "has no key for P02 (erased, or another store)" in err
    assert list(tmp_path.glob("*.png")) == [] and not (tmp_path / "report.html").exists()


def test_analyze_and_report_give_the_same_bytes_from_the_encrypted_study(studies, tmp_path, capsys, monkeypatch):
    plain, sealed, keys = studies
    # the report's platform line runs `uname -p` (a process); it is the same for both studies anyway
    monkeypatch.setattr(
        "services.experiments.report.provenance", lambda: {"python": "3", "platform": "here", "versions": {}}
    )
    outputs = {}
    for name, study in (("plain", plain), ("sealed", sealed)):
        out = tmp_path / name
        with_keys = ["--keys", str(keys)] if study is sealed else []
        # analyze's tables; the figures are the report's (Figs. 7, 8 and the questionnaire's, embedded)
        assert manami(capsys, "analyze", "--no-figure", "--study", str(study), "--out", str(out), *with_keys)[0] == 0
        code, _, err = manami(capsys, "report", str(study), "--out", str(out / "report.html"), *with_keys)
        assert code == 0, err
        # the outputs name their study folder: that is all that may differ
        outputs[name] = {p.name: p.read_bytes().replace(str(study).encode(), b"STUDY") for p in out.iterdir()}
    assert sorted(outputs["plain"]) == ["analysis.csv", "analysis.md", "report.html"]
    for name, content in outputs["plain"].items():
        assert outputs["sealed"][name] == content, name


def test_export_of_an_encrypted_study_holds_their_files_unsealed(studies, tmp_path, capsys):
    plain, sealed, keys = studies
    archives = {}
    for name, study in (("plain", plain), ("sealed", sealed)):
        out = tmp_path / f"{name}.zip"
        assert manami(capsys, "export", "P01", "--study", str(study), "--out", str(out), "--keys", str(keys))[0] == 0
        with zipfile.ZipFile(out) as archive:
            archives[name] = {info.filename: archive.read(info) for info in archive.infolist()}
    # the encrypted study's has their answers.csv besides the questionnaire rows, each of their files
    # unsealed; their answers and report rows are the plain study's byte for byte (the step logs are
    # not: each step is stamped with its wall-clock time)
    assert set(archives["sealed"]) == set(archives["plain"]) | {f"P01/{SEALED_FILE}"}
    use_keys(keys)
    for name, content in archives["sealed"].items():
        if name.startswith("P01/"):
            assert content == read_bytes(sealed / name) and not content.startswith(MAGIC), name
    for name in (FILE_NAME, "report-rows.json"):
        assert archives["sealed"][name] == archives["plain"][name], name
    assert archives["sealed"][f"P01/{SEALED_FILE}"] == archives["plain"][FILE_NAME]


def test_erase_destroys_their_key_so_a_backup_of_their_files_is_unreadable(studies, tmp_path, capsys):
    _, made, made_keys = studies
    study, keys, backup = tmp_path / "study", tmp_path / "keys.json", tmp_path / "backup"
    shutil.copytree(made, study)
    shutil.copy2(made_keys, keys)
    shutil.copytree(study / "P02", backup)
    code, said, _ = manami(capsys, "erase", "P02", "--study", str(study), "--keys", str(keys), "--yes")
    assert code == 0 and f"their keys destroyed in {keys}: P02" in said
    assert "P02" not in said.split("without their id")[-1]
    assert not (study / "P02").exists() and sorted(json.loads(keys.read_text())["keys"]) == ["P01"]
    line = (study / "erasures.jsonl").read_text()
    record = json.loads(line)
    assert record["keys_destroyed"] == 1 and record["participants"] == 1 and record["answers"] == 2
    assert "P02" not in line
    # the copy is sealed for P02, and no key opens it any more: put back, it is refused naming them
    shutil.copytree(backup, study / "P02")
    use_keys(keys)
    with pytest.raises(EncryptionError, match=r"has no key for P02 \(erased, or another store\)$"):
        read_bytes(study / "P02" / "A-frac" / "steps-frac.jsonl")
    assert read_bytes(study / "P01" / "A-frac" / "steps-frac.jsonl").startswith(b'{"')  # the others read on
    assert not_private(keys) == []


def test_new_answers_need_only_the_public_key_and_a_redo_seals_the_set_aside_part(tmp_path, capsys):
    """What the robot holds suffices to run a part and record answers; reading them needs the store."""
    study, keys = tmp_path / "study", tmp_path / "keys.json"
    assert manami(capsys, "experiment", "init", "--study", str(study), "--encrypt", "--keys", str(keys))[0] == 0
    assert manami(capsys, "participants", "add", "--study", str(study), "--id", "P05", "--keys", str(keys))[0] == 0

    class CtrlC(SimulatedRunner):
        def run(self, algorithm, folder, duration, seed, say):
            super().run(algorithm, folder, duration, seed, say)
            raise KeyboardInterrupt

    with umask(0o022), pytest.raises(KeyboardInterrupt):
        run_participant(study, "P05", CtrlC(5), pause_seconds=0, say=lambda s: None)
    # interrupted: in the clear, as the learner resumes from it
    assert (study / "P05" / "A-frac" / "steps-frac.jsonl").read_bytes().startswith(b'{"')
    code, _, _ = manami(
        capsys, "experiment", "run", "P05", "--study", str(study), "--simulated", "--steps", "5", "--redo", "A",
        "--questionnaire", "skip",
    )  # fmt: skip
    assert code == 0
    aside = next((study / "P05").glob("A-frac.interrupted-*"))
    assert all(p.read_bytes().startswith(MAGIC + b"P05\n") for p in aside.rglob("*") if p.name != "session.lock")
    code, _, _ = manami(capsys, "experiment", "answer", "P05", "--study", str(study), "--a", "1", "2", "--b", "0", "-1")
    assert code == 0 and (study / "P05" / SEALED_FILE).read_bytes().startswith(MAGIC)
    code, _, err = manami(
        capsys, "experiment", "answer", "P05", "--study", str(study), "--a", "3", "2", "--b", "0", "-1", "--replace"
    )
    assert code == 2 and "name its key store" in err  # changing them reads them
    code, out, _ = manami(capsys, "experiment", "status", "--study", str(study))
    assert code == 0 and "sealed" in out.splitlines()[1] and "answers not shown" in out
    code, out, _ = manami(capsys, "experiment", "status", "--study", str(study), "--keys", str(keys))
    assert code == 0 and "both" in out.splitlines()[1]
    assert not_private(study) == []
    assert io.StringIO(read_bytes(study / "P05" / SEALED_FILE).decode()).read().splitlines()[1] == "P05,A,frac,1,2"
