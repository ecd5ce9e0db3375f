"""A study of three participants, run under the usual umask 022, leaves nothing that another user of
the machine can read: every file it wrote is 0600 and every folder 0700 (issue 22, part 1)."""

import io
import json
import signal
import subprocess
import zipfile

import pytest

from services.testing import not_private, umask, wait_until
from services.up.processes import wait_for_port
from tests.data_page import unlisted

pytestmark = [pytest.mark.process, pytest.mark.slow]


def messages(mcap: bytes) -> list[tuple[str, int, bytes]]:
    """A recording's messages: topic, log time and data."""
    from mcap.reader import make_reader

    return [
        (channel.topic, message.log_time, message.data)
        for _, channel, message in make_reader(io.BytesIO(mcap)).iter_messages(log_time_order=False)
    ]


def run(robot, *args: str) -> str:
    """``manami ARGS`` as it is typed (no config added), its output; a failure shows it."""
    result = subprocess.run(robot.argv(*args), capture_output=True, text=True, timeout=120, env=robot.env)
    assert result.returncode == 0, f"manami {' '.join(args)}: {result.returncode}\n{result.stdout}{result.stderr}"
    return result.stdout


# a robot part on `manami up`, a recording of it, two simulated participants, a part redone and the
# analysis, figures and report, one after the other on two shared cores
@pytest.mark.timeout(300)
def test_a_study_with_a_recording_and_a_report_writes_only_private_files(bare_robot):
    root = bare_robot.folder
    study = root / "study"
    recording = study / "recordings" / "P01.mcap"
    with umask(0o022):  # every process below inherits it
        keys = root / "keys" / "study-keys.json"  # the experimenter's, outside the study
        keys.parent.mkdir(mode=0o700)
        run(bare_robot, "participants", "add", "--study", str(study), "--id", "P01", "--consent", "all")
        run(bare_robot, "participants", "key", "P01", "--study", str(study), "--key-file", str(keys), "--note", "n")
        # P01 on the robot (manami up: service logs, session summaries), recorded meanwhile
        robot_part = bare_robot.spawn(
            "experiment",
            "run",
            "P01",
            "--study",
            str(study),
            "--duration",
            "3",
            "--pause",
            "0",
            "--questionnaire",
            "skip",
            name="experiment-P01",
            read_stdout=False,
        )
        wait_for_port(bare_robot.endpoint, 60, robot_part)  # part A's router is up: the recorder can join
        recorder = bare_robot.spawn("record", str(recording), "--duration", "3", name="record", read_stdout=False)
        wait_until(lambda: not recorder.running() and not robot_part.running(), 200, "P01 and its recording to end")
        assert (robot_part.popen.returncode, recorder.popen.returncode) == (0, 0), (
            robot_part.log_text() + recorder.log_text()
        )
        run(bare_robot, "experiment", "answer", "P01", "--study", str(study), "--a", "1", "2", "--b", "0", "-1")
        # P02 simulated; P03 simulated, killed in part A, then part A redone (its folder is set aside)
        simulated = ("--study", str(study), "--simulated", "--pause", "0")
        run(bare_robot, "experiment", "run", "P02", *simulated, "--steps", "10")
        killed = bare_robot.spawn(
            "experiment", "run", "P03", *simulated, "--steps", "100000", name="experiment-P03", read_stdout=False
        )
        log = study / "P03" / "A-frac" / "steps-frac.jsonl"
        wait_until(lambda: log.exists() and len(log.read_bytes().splitlines()) >= 5, 60, "P03's first steps")
        killed.signal(signal.SIGKILL)
        wait_until(lambda: not killed.running(), 10, "P03's run to die")
        redone = run(bare_robot, "experiment", "run", "P03", *simulated, "--steps", "10", "--redo", "A")
        assert "moved the unfinished part's data to" in redone
        set_aside = sorted(p.relative_to(root).as_posix() for p in study.glob("P03/A-frac.interrupted-*/*"))
        assert "study/P03/A-frac/steps-frac.jsonl" in {p.relative_to(root).as_posix() for p in study.rglob("*")}
        assert set_aside and not_private(study / "P03") == []
        # P01 exported (their messages of the recording cut out of it), P03 erased, set-aside copy and all;
        # the analysis, the figures and the report are then made of the others
        exported = root / "export" / "P01.zip"
        run(bare_robot, "export", "P01", "--study", str(study), "--out", str(exported))
        run(bare_robot, "erase", "P03", "--study", str(study), "--yes")
        run(bare_robot, "analyze", "--study", str(study))
        run(bare_robot, "figures", "--study", str(study))
        run(bare_robot, "report", str(study))
        run(bare_robot, "sim", "--steps", "5", "--data", str(root / "sim"))

    written = sorted(p.relative_to(root).as_posix() for p in [*study.rglob("*"), *(root / "sim").rglob("*")])
    # what the study wrote, of each kind: the check below covers them all
    for expected in (
        "study/questionnaire.csv",
        "study/P01/session.json",
        "study/P01/A-frac/steps-frac.jsonl",
        "study/P01/A-frac/learner-frac.json",
        "study/P01/A-frac/session-summary.json",
        "study/P01/B-q/logs/learner.log",
        "study/P01/B-q/logs/router.log",
        "study/recordings/P01.mcap",
        "study/erasures.jsonl",
        "study/analysis.md",
        "study/analysis.csv",
        "study/analysis-questionnaire.png",
        "study/figures/fig7-q-tables.png",
        "study/report.html",
        "sim/steps-frac.jsonl",
    ):
        assert expected in written, written
    assert not any(name.startswith("study/P03") for name in written), written
    assert recording.stat().st_size > 0
    with zipfile.ZipFile(exported) as archive:
        manifest = json.loads(archive.read("manifest.json"))
        theirs = archive.read("recordings/P01.mcap")
    assert {"P01/session.json", "P01/A-frac/steps-frac.jsonl", "recordings/P01.mcap"} <= {
        entry["path"] for entry in manifest["files"]
    }
    # the recording was made during P01's part: all of it is theirs, and erasing P03 cut nothing out of it
    assert messages(theirs) == messages(recording.read_bytes()) and len(messages(theirs)) > 0
    assert not_private(study, root / "sim", root / "export", root / "keys") == []
    # every file written is of a kind the manual's data page lists (docs/participants-data.md)
    listed = [f"<study>/{p.relative_to(study).as_posix()}" for p in study.rglob("*") if p.is_file()]
    listed += [f"<data>/{p.relative_to(root / 'sim').as_posix()}" for p in (root / "sim").rglob("*") if p.is_file()]
    listed += [name.replace("study/", "<study>/", 1) for name in set_aside]
    assert unlisted(listed) == [] and len(listed) > 20, unlisted(listed)
