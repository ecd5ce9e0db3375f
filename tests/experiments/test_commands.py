"""The commands end to end, as a researcher runs them: real processes, files checked for their numbers."""

import csv
import io
import json
import subprocess
import sys

import numpy as np
import pytest
from scipy import stats

from services.experiments.questionnaire import study_answers
from services.experiments.report import load_config
from services.experiments.runners import SimulatedRunner
from services.experiments.study import load_session, participant_seed
from services.experiments.virtual import run_virtual
from protocol.steplog import read_steps

pytestmark = pytest.mark.process


def manami(*args, cwd, check=True, stdin=subprocess.DEVNULL):
    result = subprocess.run(
        [sys.executable, "-m", "services.cli", *args], cwd=cwd, capture_output=True, text=True, timeout=120, stdin=stdin
    )
    if check and result.returncode != 0:
        raise AssertionError(f"manami {' '.join(args)} exited {result.returncode}:\n{result.stdout}\n{result.stderr}")
    return result


def test_a_simulated_study_from_protocol_to_figures(tmp_path):
    study = str(tmp_path / "study")
    for participant in ("P01", "P02"):
        out = manami(
            "experiment",
            "run",
            participant,
            "--study",
            study,
            "--simulated",
            "--steps",
            "30",
            "--pause",
            "0",
            "--questionnaire",
            "prompt",
            cwd=tmp_path,
        )
        assert "not a terminal: record the answers with `manami experiment answer" in out.stdout
    assert "P02: order BA; part B (q) done, 30 steps, part A (frac) done, 30 steps" in out.stdout
    manami("experiment", "answer", "P01", "--study", study, "--a", "2", "1", "--b", "0", "-1", cwd=tmp_path)
    (tmp_path / "more.csv").write_text(
        "participant,part,interest,boredom_hardness\nP02,A,3,2\nP02,B,1,-2\nP03,A,2,0\nP03,B,-1,-3\n"
    )
    manami("experiment", "import", str(tmp_path / "more.csv"), "--study", study, cwd=tmp_path)
    bad = manami(
        "experiment", "answer", "P01", "--study", study, "--a", "9", "1", "--b", "0", "0", cwd=tmp_path, check=False
    )
    assert bad.returncode == 2
    assert "manami experiment: P01 part A interest: 9 is outside the 7-point scale -3..+3" in bad.stderr
    status = manami("experiment", "status", "--study", study, cwd=tmp_path).stdout
    # P03's answers came by import, with no session in this folder: counted all the same
    assert status.splitlines() == [
        "participant  order part A                       part B                       runner     answers in consent",
        "P01          AB    frac: done, 30 steps         q: done, 30 steps            simulated  both       -",
        "P02          BA    frac: done, 30 steps         q: done, 30 steps            simulated  both       -",
        "P03          -     no session here              no session here              -          both       -",
        "3 participants (2 with sessions here, 2 complete; 3 with both parts' answers); order AB 1, BA 1",
    ]

    analysis = manami("analyze", "--study", study, cwd=tmp_path).stdout
    # FRAC interest 2, 3, 2 against Q 0, 1, -1: t = (7/3) / sqrt((1/3) / 3 + 1 / 3) = 3.5
    assert "| interest | 2.33 ± 0.58 (n=3) | 0.00 ± 1.00 (n=3) | 3.50 | 3.20 | p = 0.04 (0.0357) |" in analysis
    rows = list(csv.DictReader(io.StringIO((tmp_path / "study" / "analysis.csv").read_text())))
    assert float(rows[0]["t"]) == pytest.approx(3.5)
    assert float(rows[0]["p"]) == pytest.approx(stats.ttest_ind([2, 3, 2], [0, 1, -1], equal_var=False).pvalue)
    assert (tmp_path / "study" / "analysis-questionnaire.png").stat().st_size > 3000

    figures = manami("figures", "--study", study, cwd=tmp_path).stdout
    assert "P01: frac 30 steps" in figures
    for name in ("fig7-q-tables.png", "fig8-talk.png"):
        assert (tmp_path / "study" / "figures" / name).stat().st_size > 5000


def test_analyze_paper_prints_the_papers_p_values(tmp_path):
    out = manami("analyze", "--paper", "--out", str(tmp_path), cwd=tmp_path).stdout
    assert "p = 0.09 (0.0908)" in out and "p < 0.01 (0.0064)" in out
    assert (tmp_path / "paper.md").read_text().startswith("## The paper's results")


def test_analyze_with_no_answers_says_so(tmp_path):
    (tmp_path / "study").mkdir()
    out = manami("analyze", "--study", str(tmp_path / "study"), cwd=tmp_path, check=False)
    assert out.returncode == 2 and "no answers recorded yet" in out.stderr


def test_virtual_writes_tables_plots_and_a_record_that_repeats_the_run(tmp_path):
    out = manami(
        "virtual",
        "--participants",
        "300",
        "--steps",
        "40",
        "--algorithms",
        "frac,q,ducb",
        "--seed",
        "5",
        "--out",
        str(tmp_path / "v"),
        cwd=tmp_path,
    )
    assert "frac against each other algorithm" in out.stdout
    assert "300/300" not in out.stdout and "40/40" in out.stderr  # the progress bar goes to stderr
    record = json.loads((tmp_path / "v" / "results.json").read_text())
    assert record["config"]["participants"] == 300 and record["config"]["seed"] == 5
    assert record["seeds"]["population"] == [5, 0]
    config = load_config(tmp_path / "v" / "results.json")
    again = run_virtual(config)
    summary = list(csv.DictReader(io.StringIO((tmp_path / "v" / "summary.csv").read_text())))
    assert [r["algorithm"] for r in summary] == ["frac", "q", "ducb"]
    for row in summary:
        run = again.runs[row["algorithm"]]
        assert float(row["engagement"]) == run.mean_engagement.mean()  # repr round-trips exactly
        assert float(row["interest_mean"]) == run.interest.mean()
    pairs = list(csv.DictReader(io.StringIO((tmp_path / "v" / "pairs.csv").read_text())))
    assert len(pairs) == 3 * 3
    per_step = np.loadtxt(tmp_path / "v" / "per-step.csv", delimiter=",", skiprows=1)
    assert per_step.shape == (40, 1 + 3 * 3)
    assert np.array_equal(per_step[:, 1], again.runs["frac"].engagement_mean)
    for name in ("engagement.png", "questionnaire.png"):
        assert (tmp_path / "v" / name).stat().st_size > 5000
    bad = manami("virtual", "--algorithms", "frac,sarsa", "--out", str(tmp_path / "w"), cwd=tmp_path, check=False)
    assert bad.returncode == 2 and "unknown algorithm(s) ['sarsa']" in bad.stderr


def test_virtual_runs_a_config_file_with_other_parameters(tmp_path):
    config = {
        "participants": 50,
        "steps": 20,
        "algorithms": ["frac"],
        "seed": 2,
        "learner": {"t_f": 3, "c_m": 5.0},
        "person": {"recovery": 0.5},
    }
    (tmp_path / "config.json").write_text(json.dumps(config))
    manami(
        "virtual",
        "--repeat",
        str(tmp_path / "config.json"),
        "--out",
        str(tmp_path / "v"),
        "--no-plots",
        "--quiet",
        cwd=tmp_path,
    )
    recorded = json.loads((tmp_path / "v" / "results.json").read_text())["config"]
    assert recorded["learner"]["t_f"] == 3 and recorded["person"]["recovery"] == 0.5
    (tmp_path / "bad.json").write_text(json.dumps({"participants": 50, "learner": {"alpha": 2}}))
    bad = manami(
        "virtual", "--repeat", str(tmp_path / "bad.json"), "--out", str(tmp_path / "w"), cwd=tmp_path, check=False
    )
    assert bad.returncode == 2 and "not a virtual experiment config" in bad.stderr and "alpha" in bad.stderr


@pytest.mark.timeout(240)  # a whole simulated study with its questionnaire and analysis: 25-80 s on 2 loaded cores
def test_a_simulated_study_answers_its_own_questionnaire(tmp_path):
    study = tmp_path / "study"
    for participant in ("S01", "S02", "S03", "S04"):
        out = manami(
            "experiment",
            "run",
            participant,
            "--study",
            str(study),
            "--simulated",
            "--steps",
            "50",
            "--pause",
            "0",
            cwd=tmp_path,
        ).stdout
        assert f"{participant}: the simulated person answered part A interest" in out
    answers = study_answers(study)
    assert len(answers) == 8
    runner = SimulatedRunner(50, person_seed=participant_seed("S03") + 1)
    record = load_session(study, "S03")
    for part in record.parts:
        recorded = next(a for a in answers if a.participant == "S03" and a.part == part.part)
        assert runner.answer(study / "S03" / part.folder, part.seed) == (recorded.interest, recorded.boredom_hardness)
    again = manami("experiment", "run", "S03", "--study", str(study), "--simulated", "--steps", "50", cwd=tmp_path)
    assert "S03: answers already recorded; kept" in again.stdout
    assert "| boredom hardness |" in manami("analyze", "--study", str(study), "--no-figure", cwd=tmp_path).stdout
    # a log this person did not answer is refused
    other = SimulatedRunner(50, person_seed=participant_seed("S01") + 1)
    with pytest.raises(RuntimeError, match="was not answered by this simulated person"):
        other.answer(study / "S03" / "A-frac", record.part("A").seed)
    refused = manami(
        "experiment", "run", "S09", "--study", str(study), "--questionnaire", "simulated", cwd=tmp_path, check=False
    )
    assert refused.returncode == 2 and "needs --simulated" in refused.stderr


def test_a_simulated_run_has_no_pause_unless_asked_and_ctrl_c_in_a_pause_is_clean(tmp_path):
    import signal
    import time

    study = str(tmp_path / "study")
    out = manami("experiment", "run", "S01", "--study", study, "--simulated", "--steps", "5", cwd=tmp_path).stdout
    assert "pause" not in out and load_session(study, "S01").pause_seconds == 0
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "services.cli",
            "experiment",
            "run",
            "S02",
            "--study",
            study,
            "--simulated",
            "--steps",
            "5",
            "--pause",
            "60",
        ],
        cwd=tmp_path,
        text=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        first = [process.stdout.readline() for _ in range(3)]
        assert first[2] == "pause: 60 s left before the next part\n", first
        process.send_signal(signal.SIGINT)
        started = time.monotonic()
        out, err = process.communicate(timeout=30)
    finally:  # a run that did not end fails this test alone, not the next ones with a leaked process
        if process.poll() is None:
            process.kill()
            process.communicate()
    assert process.returncode == 130 and time.monotonic() - started < 10
    assert err == "\nS02: stopped; `manami experiment status` shows where\n"  # no traceback of any kind
    assert [(p.part, p.status) for p in load_session(study, "S02").parts] == [("B", "done"), ("A", "pending")]


def test_a_study_compares_any_two_registered_algorithms(tmp_path):
    """Parts A and B with discounted UCB and FRAC: their folders, logs and answers carry those names; the
    participant keeps them; an unregistered name is refused naming the choices."""
    study = tmp_path / "study"
    out = manami(
        "experiment",
        "run",
        "S05",
        "--study",
        str(study),
        "--simulated",
        "--steps",
        "20",
        "--pause",
        "0",
        "--algorithms",
        "ducb,frac",
        cwd=tmp_path,
    ).stdout
    assert "part A (ducb) done, 20 steps" in out and "part B (frac) done, 20 steps" in out
    record = load_session(study, "S05")
    assert record.algorithms == {"A": "ducb", "B": "frac"}
    assert [r.algorithm for r in read_steps(study / "S05" / "A-ducb" / "steps-ducb.jsonl")] == ["ducb"] * 20
    assert {(a.part, a.algorithm) for a in study_answers(study)} == {("A", "ducb"), ("B", "frac")}
    again = manami(
        "experiment",
        "run",
        "S05",
        "--study",
        str(study),
        "--simulated",
        "--steps",
        "20",
        "--algorithms",
        "frac,q",
        cwd=tmp_path,
        check=False,
    )
    assert again.returncode != 0 and "already runs parts A, B with ducb, frac" in again.stderr
    bad = manami(
        "experiment",
        "run",
        "S07",
        "--study",
        str(study),
        "--simulated",
        "--algorithms",
        "frac,sarsa",
        cwd=tmp_path,
        check=False,
    )
    assert bad.returncode == 2 and "expected one of frac, q, random, egreedy, ducb, recovering" in bad.stderr
