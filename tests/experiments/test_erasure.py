"""manami export, erase and retention on a study made by the real commands (in this process, no bus):
three simulated participants, one part interrupted and redone (its data set aside), answers of one
more without a session, one added and not run yet, and a recording of the study's times. The runs'
times are then moved to days of our choosing (P01 200 days ago, P02 100, P03 10), so what falls in
whose time range, and who is old, is known by hand. Every command runs under umask 022."""

from __future__ import annotations

import hashlib
import io
import json
import shutil
import stat
import time
import zipfile
from pathlib import Path

import msgspec
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from protocol.codec import encode_json
from protocol.schemas import MESSAGE_ENCODING, SCHEMA_ENCODING, schema_bytes, schema_name
from services.cli import main
from services.experiments.erasure import ERASURE_FILE, KEY_ENTRY, MARGIN, close_runs, parse_age
from services.experiments.keyfile import KeyFile
from services.experiments.questionnaire import study_answers
from services.experiments.runners import SimulatedRunner
from services.experiments.study import load_session, run_participant, save_session
from services.learner.folderlock import FolderLock
from services.testing import not_private, step_record, umask

DAY = 86400.0
NOW = time.time()
#: each participant's runs, part by part, in seconds from the day they came (P01's part A twice: the redo)
RUNS = {
    "P01": (NOW - 200 * DAY, {"A": [(0, 300), (400, 700)], "B": [(800, 1100)]}),
    "P02": (NOW - 100 * DAY, {"B": [(0, 600)], "A": [(700, 1300)]}),
    "P03": (NOW - 10 * DAY, {"A": [(0, 600)], "B": [(700, 1300)]}),
}
P01, P02, P03 = (RUNS[p][0] for p in ("P01", "P02", "P03"))
#: the recording's messages: (when, whose); the step number of each is its index here
MESSAGES = [
    (P01 - 5, None),
    (P01 + 100, "P01"),  # part A, first run
    (P01 + 350, None),  # between part A's runs: nobody's
    (P01 + 700 + MARGIN / 2, "P01"),  # within the margin after part A's second run
    (P01 + 1000, "P01"),  # part B
    (P01 + 1100 + 1.5 * MARGIN, None),  # past the margin
    (P02 + 10, "P02"),
    (P02 + 1000, "P02"),
    (P03 + 100, "P03"),
]
TOPIC = "manami/r1/learner/step"


class CtrlC(SimulatedRunner):
    """Part A stopped by Ctrl-C after 4 steps, as the terminal does it."""

    def run(self, algorithm, folder, duration, seed, say):
        from services.sim.offline import run_offline_session

        def on_step(line):
            if int(line.split()[1]) == 4:
                raise KeyboardInterrupt

        run_offline_session(algorithm, steps=self.steps, seed=seed, data_dir=folder, on_step=on_step)


def manami(capsys, *args: str, answer: str | None = None, monkeypatch=None) -> tuple[int, str, str]:
    """``manami ARGS`` in this process under umask 022: exit code, stdout, stderr."""
    if answer is not None:
        monkeypatch.setattr("sys.stdin", io.StringIO(answer))
    with umask(0o022):
        code = main(list(args))
    out = capsys.readouterr()
    return code, out.out, out.err


def write_recording(path: Path) -> None:
    with path.open("wb") as handle:
        writer = Writer(handle)
        writer.start(profile="", library="manami")
        schema = writer.register_schema(
            schema_name(type(step_record())), SCHEMA_ENCODING, schema_bytes(type(step_record()))
        )
        channel = writer.register_channel(TOPIC, MESSAGE_ENCODING, schema)
        for index, (when, _) in enumerate(MESSAGES):
            stamp = int(when * 1e9)
            writer.add_message(channel, stamp, encode_json(step_record(step=index)), stamp, index)
        writer.finish()


def recorded_steps(path: Path) -> list[int]:
    with path.open("rb") as handle:
        reader = make_reader(handle)
        return [msgspec.json.decode(m.data)["step"] for _, _, m in reader.iter_messages(log_time_order=False)]


def tree(folder: Path) -> dict[str, str]:
    """Every file under ``folder``: its path and SHA-256."""
    return {
        p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="module")
def made(tmp_path_factory) -> Path:
    study = tmp_path_factory.mktemp("made") / "study"
    with umask(0o022):
        with pytest.raises(KeyboardInterrupt):
            run_participant(study, "P01", CtrlC(10), pause_seconds=0, say=lambda s: None)
        for participant, *more in (("P01", "--redo", "A"), ("P02",), ("P03",)):
            assert (
                main(["experiment", "run", participant, "--study", str(study), "--simulated", "--steps", "10", *more])
                == 0
            )
        assert main(["experiment", "answer", "P09", "--study", str(study), "--a", "1", "2", "--b", "0", "-1"]) == 0
        assert main(["participants", "add", "--study", str(study)]) == 0
        # session.json keeps each run's times: P01's part A ran twice (stopped by Ctrl-C, then redone)
        record = load_session(study, "P01")
        runs = {part.part: part.runs for part in record.parts}
        assert [len(runs["A"]), len(runs["B"])] == [2, 1]
        (a1, a1_end), (a2, a2_end), (b, b_end) = *runs["A"], *runs["B"]
        assert a1 <= a1_end <= a2 <= a2_end <= b <= b_end
        for participant, (day, parts) in RUNS.items():
            record = load_session(study, participant)
            for part in record.parts:
                part.runs = [(day + start, day + end) for start, end in parts[part.part]]
                part.started, part.finished = part.runs[0][0], part.runs[-1][1]
            save_session(study, record)
        (study / "recordings").mkdir(mode=0o700)
        write_recording(study / "recordings" / "study.mcap")
        (study / "recordings" / "study.mcap").chmod(0o600)
    assert len(list((study / "P01").glob("A-frac.interrupted-*"))) == 1  # the set-aside copy
    return study


@pytest.fixture
def study(made, tmp_path) -> Path:
    copy = tmp_path / "study"
    shutil.copytree(made, copy)
    return copy


def test_export_holds_everything_of_one_participant_with_each_file_s_sha256(study, tmp_path, capsys):
    out = tmp_path / "P01.zip"
    code, said, _ = manami(capsys, "export", "P01", "--study", str(study), "--out", str(out))
    assert code == 0 and f"wrote {out}" in said
    assert not_private(out) == []
    with zipfile.ZipFile(out) as archive:
        members = {info.filename: archive.read(info) for info in archive.infolist()}
        modes = {info.external_attr >> 16 & 0o777 for info in archive.infolist()}
    assert modes == {0o600}
    folder = {
        f"P01/{name}" for name in tree(study / "P01") if not name.endswith("session.lock")
    }  # every file of their folder: the set-aside part too
    assert any(".interrupted-" in name for name in folder)
    extra = {"questionnaire.csv", "recordings/study.mcap", "time-ranges.json", "report-rows.json", "manifest.json"}
    assert set(members) == folder | extra
    for name in folder:
        assert members[name] == (study / name).read_bytes()
    manifest = json.loads(members["manifest.json"])
    assert manifest["participant"] == "P01"
    assert {e["path"]: e["sha256"] for e in manifest["files"]} == {
        name: hashlib.sha256(content).hexdigest() for name, content in members.items() if name != "manifest.json"
    }
    rows = members["questionnaire.csv"].decode().splitlines()
    assert rows[0] == "participant,part,algorithm,interest,boredom_hardness" and len(rows) == 3
    assert {row.split(",")[0] for row in rows[1:]} == {"P01"}
    (tmp_path / "theirs.mcap").write_bytes(members["recordings/study.mcap"])
    assert recorded_steps(tmp_path / "theirs.mcap") == [1, 3, 4]
    ranges = json.loads(members["time-ranges.json"])
    spans = [(r["start_s"], r["end_s"]) for r in ranges["ranges"]]
    assert spans == [(P01 + a - MARGIN, P01 + b + MARGIN) for a, b in ((0, 300), (400, 700), (800, 1100))]
    assert ranges["recordings"] == {"recordings/study.mcap": 3}
    report = json.loads(members["report-rows.json"])
    assert report["participant"]["id"] == "P01" and report["participant"]["complete"] is True
    assert [(p["part"], p["status"], p["steps"]) for p in report["parts"]] == [("A", "done", 10), ("B", "done", 10)]


def test_export_refuses_an_archive_that_exists_or_would_be_inside_the_study(study, tmp_path, capsys):
    (tmp_path / "there.zip").write_bytes(b"mine")
    for out in (tmp_path / "there.zip", study / "P01" / "x.zip", study / "exports" / "P01.zip"):
        code, _, err = manami(capsys, "export", "P01", "--study", str(study), "--out", str(out))
        assert code == 2 and str(out) in err
    assert (tmp_path / "there.zip").read_bytes() == b"mine" and not (study / "P01" / "x.zip").exists()
    assert not (study / "exports").exists()


def test_erase_removes_every_trace_and_leaves_the_others_whole(study, capsys):
    manami(capsys, "analyze", "--study", str(study), "--no-figure")
    before = tree(study)
    code, said, _ = manami(capsys, "erase", "P01", "--study", str(study), "--yes")
    assert code == 0, said
    assert "3 messages cut out of" in said and "answers in questionnaire.csv" in said
    assert not (study / "P01").exists()
    assert not (study / "analysis.md").exists() and not (study / "analysis.csv").exists()  # made with their answers
    for path in study.rglob("*"):
        if path.is_file():
            assert b"P01" not in path.read_bytes(), path
    after = tree(study)
    changed = {"questionnaire.csv", "recordings/study.mcap", ERASURE_FILE}
    assert {n: h for n, h in after.items() if n not in changed} == {
        n: h
        for n, h in before.items()
        if not n.startswith("P01/") and n not in changed | {"analysis.md", "analysis.csv"}
    }
    assert {(a.participant, a.part) for a in study_answers(study)} == {
        (p, part) for p in ("P02", "P03", "P09") for part in "AB"
    }
    assert recorded_steps(study / "recordings" / "study.mcap") == [0, 2, 5, 6, 7, 8]
    erasures = (study / ERASURE_FILE).read_text().splitlines()
    assert len(erasures) == 1
    assert json.loads(erasures[0]) == {
        "date": time.strftime("%Y-%m-%d", time.gmtime()),
        "participants": 1,
        "why": "on request",
        "files": len([n for n in before if n.startswith("P01/") and not n.endswith("session.lock")]),
        "answers": 2,
        "recording_messages": 3,
    }
    # the others' study goes on: status and the analysis (the report, which starts a process to name the
    # platform, is made after an erasure in tests/experiments/test_private_study.py)
    code, said, _ = manami(capsys, "experiment", "status", "--study", str(study))
    assert code == 0 and "P01" not in said and "4 participants (2 with sessions here, 2 complete" in said
    assert manami(capsys, "analyze", "--study", str(study), "--no-figure")[0] == 0
    assert not_private(study) == []


@pytest.mark.parametrize(("reply", "erased"), [("yes\n", True), ("y\n", True), ("no\n", False), ("", False)])
def test_erase_asks_first(study, capsys, monkeypatch, reply, erased):
    before = tree(study)
    code, said, _ = manami(capsys, "erase", "P02", "--study", str(study), answer=reply, monkeypatch=monkeypatch)
    assert "P02: " in said and "erase? type yes: " in said
    assert (code, (study / "P02").exists()) == ((0, False) if erased else (1, True))
    if not erased:
        assert "nothing was erased" in said and tree(study) == before


@pytest.mark.parametrize("participant", ["P05", "recordings", "../P01"])
@pytest.mark.parametrize("command", ["erase", "export"])
def test_a_participant_not_in_the_study_is_named_in_one_line_and_nothing_changes(
    study, tmp_path, capsys, command, participant
):
    before = tree(study)
    more = ["--yes"] if command == "erase" else ["--out", str(tmp_path / "out.zip")]
    code, said, err = manami(capsys, command, participant, "--study", str(study), *more)
    assert code == 2 and said == "" and len(err.splitlines()) == 1 and participant in err
    assert tree(study) == before and not (tmp_path / "out.zip").exists()


def test_a_participant_being_run_is_not_erased(study, capsys):
    before = tree(study)
    with FolderLock(study / "P02", "manami experiment run"):
        code, _, err = manami(capsys, "erase", "P02", "--study", str(study), "--yes")
    assert code == 2 and "is in use by another session" in err and "manami experiment run" in err
    assert {n: h for n, h in tree(study).items() if not n.endswith("session.lock")} == {
        n: h for n, h in before.items() if not n.endswith("session.lock")
    }


def test_a_recording_that_does_not_read_whole_is_refused_before_anything_changes(study, capsys):
    recording = study / "recordings" / "study.mcap"
    recording.write_bytes(recording.read_bytes()[:-300])  # the recorder killed before its summary
    before = tree(study)
    code, _, err = manami(capsys, "erase", "P01", "--study", str(study), "--yes")
    assert code == 2 and str(recording) in err and "nothing was changed" in err
    assert tree(study) == before


def test_retention_erases_those_last_seen_longer_ago(study, capsys):
    code, said, _ = manami(capsys, "retention", "--study", str(study), "--older-than", "90d", "--yes")
    assert code == 0, said
    assert "P09: only answers" in said and "erased 2 participants" in said and "(P01, P02)" in said
    assert not (study / "P01").exists() and not (study / "P02").exists() and (study / "P03").exists()
    assert recorded_steps(study / "recordings" / "study.mcap") == [0, 2, 5, 8]
    assert {a.participant for a in study_answers(study)} == {"P03", "P09"}
    record = json.loads((study / ERASURE_FILE).read_text())
    assert (record["participants"], record["why"], record["answers"], record["recording_messages"]) == (
        2,
        "retention: last seen more than 90d ago",
        4,
        5,
    )
    code, said, _ = manami(capsys, "retention", "--study", str(study), "--older-than", "90d", "--yes")
    assert code == 0 and "nothing was erased" in said
    assert len((study / ERASURE_FILE).read_text().splitlines()) == 1
    assert manami(capsys, "experiment", "status", "--study", str(study))[0] == 0
    assert manami(capsys, "analyze", "--study", str(study), "--no-figure")[0] == 0
    assert not_private(study) == []


@pytest.mark.parametrize(
    ("runs", "mtimes", "closed"),
    [
        ([(10.0, 20.0)], [], [(10.0, 20.0)]),
        # a killed run ends at the last change to their files before their next run began
        ([(30.0, 40.0), (10.0, None)], [5.0, 12.0, 18.0, 35.0], [(10.0, 18.0), (30.0, 40.0)]),
        ([(10.0, None)], [50.0, 60.0], [(10.0, 60.0)]),
        ([(10.0, None)], [], [(10.0, 10.0)]),
    ],
)
def test_a_run_without_an_end_is_closed_by_its_files(runs, mtimes, closed):
    assert close_runs(runs, mtimes) == closed


@pytest.mark.parametrize(("text", "seconds"), [("90d", 90 * DAY), ("1d", DAY), (" 30d ", 30 * DAY)])
def test_ages_are_days(text, seconds):
    assert parse_age(text) == seconds


@pytest.mark.parametrize("text", ["90", "0d", "3w", "-1d", "d"])
def test_other_ages_are_refused(text):
    with pytest.raises(ValueError, match="give a number of days"):
        parse_age(text)


def test_erasing_one_added_and_never_run_keeps_the_outputs_made_without_them(study, capsys):
    (added,) = [p.name for p in study.glob("P-*")]
    manami(capsys, "analyze", "--study", str(study), "--no-figure")
    analysis = (study / "analysis.md").read_bytes()
    code, said, _ = manami(capsys, "erase", added, "--study", str(study), "--yes")
    assert code == 0 and f"{added}: 1 files in" in said and "made from their data" not in said
    assert not (study / added).exists() and (study / "analysis.md").read_bytes() == analysis
    record = json.loads((study / ERASURE_FILE).read_text())
    assert (record["files"], record["answers"], record["recording_messages"]) == (1, 0, 0)


def test_erasing_one_with_only_answers_here_removes_their_rows_and_the_outputs_made_with_them(study, capsys):
    manami(capsys, "analyze", "--study", str(study), "--no-figure")
    before = tree(study)
    code, said, _ = manami(capsys, "erase", "P09", "--study", str(study), "--yes")
    assert code == 0 and "P09: no folder, 2 answers in questionnaire.csv" in said
    assert "P09" not in {a.participant for a in study_answers(study)} and not (study / "analysis.md").exists()
    assert recorded_steps(study / "recordings" / "study.mcap") == list(range(len(MESSAGES)))  # no time of theirs
    assert {n for n, h in tree(study).items() if before.get(n) != h} == {"questionnaire.csv", ERASURE_FILE}


@pytest.fixture
def keys(study, tmp_path) -> Path:
    """The experimenter's key file of the study: a note of P01, P02 and P03, and an entry kept by hand."""
    path = tmp_path / "study-keys.json"
    for participant in ("P01", "P02", "P03"):
        KeyFile(path, study).set_note(participant, f"child {participant}")
    content = json.loads(path.read_text())
    content["participants"]["P02"]["parent"] = "by phone"
    path.write_text(json.dumps(content))
    return path


def test_export_holds_their_key_file_entry_only_when_asked(study, keys, tmp_path, capsys):
    asked, not_asked = tmp_path / "asked.zip", tmp_path / "not-asked.zip"
    before = keys.read_bytes()
    assert manami(capsys, "export", "P02", "--study", str(study), "--out", str(not_asked))[0] == 0
    code, _, _ = manami(capsys, "export", "P02", "--study", str(study), "--out", str(asked), "--key-file", str(keys))
    assert code == 0 and keys.read_bytes() == before
    with zipfile.ZipFile(not_asked) as archive:
        plain = set(archive.namelist())
    with zipfile.ZipFile(asked) as archive:
        members = {name: archive.read(name) for name in archive.namelist()}
    assert KEY_ENTRY not in plain and set(members) == plain | {KEY_ENTRY}
    entry = json.loads(members[KEY_ENTRY])
    assert entry == {
        "participant": "P02",
        "entry": {"added": entry["entry"]["added"], "note": "child P02", "parent": "by phone"},
    }
    listed = {e["path"]: e["sha256"] for e in json.loads(members["manifest.json"])["files"]}
    assert listed[KEY_ENTRY] == hashlib.sha256(members[KEY_ENTRY]).hexdigest()
    # asked for an entry the key file does not hold: refused, nothing written
    code, _, err = manami(
        capsys, "export", "P09", "--study", str(study), "--out", str(tmp_path / "P09.zip"), "--key-file", str(keys)
    )
    assert code == 2 and f"the key file {keys} holds nothing of P09; nothing was written" in err
    assert not (tmp_path / "P09.zip").exists()


def test_erase_with_the_key_file_removes_their_entry_and_the_record_counts_it(study, keys, capsys):
    code, said, _ = manami(capsys, "erase", "P02", "--study", str(study), "--yes", "--key-file", str(keys))
    assert code == 0 and f"their entries in the key file {keys}: P02" in said
    kept = json.loads(keys.read_text())["participants"]
    assert {p: e["note"] for p, e in kept.items()} == {"P01": "child P01", "P03": "child P03"}
    assert stat.S_IMODE(keys.stat().st_mode) == 0o600
    record = json.loads((study / ERASURE_FILE).read_text())
    assert (record["files"] > 0, record["key_file_entries"]) == (True, 1)
    assert (
        b"P02" not in (study / ERASURE_FILE).read_bytes()
        and str(keys).encode() not in (study / ERASURE_FILE).read_bytes()
    )
    # one the key file holds nothing of: erased, and the record says none was removed there
    code, said, _ = manami(capsys, "erase", "P09", "--study", str(study), "--yes", "--key-file", str(keys))
    assert code == 0 and "their entries in the key file" in said and "none of them" in said
    assert json.loads((study / ERASURE_FILE).read_text().splitlines()[1])["key_file_entries"] == 0
    # without --key-file the line is what it always was, and erase says what it leaves in the key file
    code, said, _ = manami(capsys, "erase", "P03", "--study", str(study), "--yes")
    assert code == 0 and "--key-file removes their entry there" in said
    assert "key_file_entries" not in json.loads((study / ERASURE_FILE).read_text().splitlines()[2])
    assert "P03" in json.loads(keys.read_text())["participants"]


def test_retention_with_the_key_file_removes_the_entries_of_those_it_erases(study, keys, capsys):
    code, said, _ = manami(
        capsys, "retention", "--study", str(study), "--older-than", "90d", "--yes", "--key-file", str(keys)
    )
    assert code == 0 and f"their entries in the key file {keys}: P01, P02" in said
    assert list(json.loads(keys.read_text())["participants"]) == ["P03"]
    assert json.loads((study / ERASURE_FILE).read_text())["key_file_entries"] == 2
