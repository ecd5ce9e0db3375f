"""The analysis tables and the figures' data: the arrays each figure plots, checked against their sources."""

import csv
import io

import numpy as np
import pytest
from scipy import stats

from protocol.catalogue import load_catalogue
from protocol.steplog import read_steps
from services.experiments.analysis import analyze, csv_table, markdown_table, paper_results
from services.experiments.figures import (
    figure_engagement,
    figure_q_tables,
    figure_questionnaire,
    figure_talk,
    figure_virtual_questionnaire,
    load_study_logs,
    replay_q_table,
    talk_scores,
)
from services.experiments.questionnaire import Answer
from services.experiments.runners import SimulatedRunner
from services.experiments.study import run_participant
from services.experiments.virtual import VirtualConfig, run_virtual
from services.learner.params import LearnerParams
from services.learner.persistence import load_learner
from services.participant.settings import PersonParams
from services.sim import run_offline_session

CATALOGUE = load_catalogue()


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    folder = tmp_path_factory.mktemp("study")
    for participant in ("P01", "P02"):
        run_participant(folder, participant, SimulatedRunner(80, person_seed=7), pause_seconds=0, say=lambda s: None)
    return folder


def test_analysis_of_answers_is_scipys_welch():
    answers = [Answer(f"P0{i}", "A", "frac", x, y) for i, (x, y) in enumerate([(2, 1), (3, 2), (2, -1)], 1)]
    answers += [Answer(f"P0{i}", "B", "q", x, y) for i, (x, y) in enumerate([(0, -2), (1, -1), (-1, -3)], 1)]
    interest, boredom = analyze(answers)
    expected = stats.ttest_ind([2, 3, 2], [0, 1, -1], equal_var=False)
    assert interest.test.p == pytest.approx(expected.pvalue) and interest.test.t == pytest.approx(expected.statistic)
    assert (interest.test.mean_a, interest.test.mean_b) == (pytest.approx(7 / 3), 0.0)
    assert boredom.test.p == pytest.approx(stats.ttest_ind([1, 2, -1], [-2, -1, -3], equal_var=False).pvalue)
    with pytest.raises(ValueError, match="1 FRAC and 1 Q-learning answers"):
        analyze(answers[:1] + answers[3:4])


def test_tables_report_the_papers_numbers():
    results = paper_results()
    md = markdown_table(results)
    assert "| interest | 2.17 ± 0.41 (n=6) | 0.67 ± 1.75 (n=6) | 2.04 | 5.55 | p = 0.09 (0.0908) |" in md
    assert "| boredom hardness | 1.17 ± 1.72 (n=6) | -1.80 ± 0.98 (n=6) | 3.67 | 7.94 | p < 0.01 (0.0064) |" in md
    rows = list(csv.DictReader(io.StringIO(csv_table(results))))
    assert [r["question"] for r in rows] == ["interest", "boredom_hardness"]
    assert float(rows[0]["p"]) == pytest.approx(0.09078, abs=1e-5)
    assert float(rows[1]["frac_sd"]) == 1.72 and int(rows[1]["q_n"]) == 6


@pytest.mark.parametrize("algorithm", ["frac", "q"])
def test_q_table_replayed_from_the_log_is_the_learners_own(tmp_path, algorithm):
    # a person who likes little, so penalties run long and FRAC forgets
    dull = PersonParams(preferences=(0.1, 0.05, 0.2, 0.1, 0.05))
    run_offline_session(algorithm, steps=400, seed=2, data_dir=tmp_path, person=dull)
    records = list(read_steps(tmp_path / f"steps-{algorithm}.jsonl"))
    assert any(r.forgot for r in records) == (algorithm == "frac")
    table = replay_q_table(records, algorithm, CATALOGUE)
    assert np.array_equal(table, load_learner(tmp_path / f"learner-{algorithm}.json").q)
    if algorithm == "frac":
        with pytest.raises(ValueError, match="other learner parameters"):
            replay_q_table(records, algorithm, CATALOGUE, params=LearnerParams(t_f=25))
    with pytest.raises(ValueError, match="is from 'frac'|is from 'q'"):
        replay_q_table(records, "q" if algorithm == "frac" else "frac", CATALOGUE)


def test_fig7_plots_each_sessions_q_table(study):
    sessions = load_study_logs(study)
    assert sorted(sessions) == ["P01", "P02"] and sorted(sessions["P01"]) == ["frac", "q"]
    tables = {p: {a: replay_q_table(r, a, CATALOGUE) for a, r in parts.items()} for p, parts in sessions.items()}
    path = study / "fig7.png"
    figure = figure_q_tables(tables, CATALOGUE, path=path)
    assert path.stat().st_size > 5000
    heatmaps = [ax for ax in figure.axes if ax.images]
    assert [ax.get_title(loc="left") for ax in heatmaps] == [
        "P01 FRAC-Q-learning",
        "P01 Q-learning",
        "P02 FRAC-Q-learning",
        "P02 Q-learning",
    ]
    for ax, (participant, algorithm) in zip(heatmaps, [("P01", "frac"), ("P01", "q"), ("P02", "frac"), ("P02", "q")]):
        plotted = np.asarray(ax.images[0].get_array())
        expected = load_learner(
            study / participant / f"{'A-frac' if algorithm == 'frac' else 'B-q'}/learner-{algorithm}.json"
        ).q
        assert plotted.shape == ((4, 5) if algorithm == "frac" else (4, 45))
        assert np.array_equal(plotted, expected)
    assert [t.get_text() for t in heatmaps[0].get_xticklabels()] == list(CATALOGUE.categories)
    # one colour scale: every panel's, symmetric about 0 at the largest |Q| of all; one labelled colour bar
    limit = max(float(np.abs(t).max()) for parts in tables.values() for t in parts.values())
    assert {ax.images[0].get_clim() for ax in heatmaps} == {(-limit, limit)}
    bars = [ax for ax in figure.axes if ax.get_label() == "<colorbar>"]
    assert len(bars) == 1 and bars[0].get_ylabel().startswith("Q-value (one scale for every panel")
    # Q-learning's columns are the actions by name, the categories named above them and divided by lines
    q_panel = heatmaps[3]  # the last row's names them for the column
    assert [t.get_text() for t in q_panel.get_xticklabels()] == [a.id for a in CATALOGUE.actions]
    (top,) = q_panel.child_axes
    assert [t.get_text() for t in top.get_xticklabels()] == list(CATALOGUE.categories)
    boundaries = sorted(line.get_xdata()[0] for line in q_panel.lines)
    assert boundaries == [members[0] - 0.5 for members in CATALOGUE.actions_in[1:]]  # 2.5, 7.5, 18.5, 28.5


def test_fig8_plots_the_talk_score_of_every_step_a_panel_per_learner(study):
    sessions = load_study_logs(study)
    scores = {p: {a: talk_scores(r) for a, r in parts.items()} for p, parts in sessions.items()}
    figure = figure_talk(scores, path=study / "fig8.png", window=4)
    panels = [ax for ax in figure.axes if ax.lines]
    assert len(panels) == 4  # P01 FRAC, P01 Q, P02 FRAC, P02 Q: the learners never overlap
    learners = (("frac", "FRAC-Q-learning"), ("q", "Q-learning"))
    for ax, (participant, algorithm, label) in zip(
        panels, [(p, *learner) for p in ("P01", "P02") for learner in learners]
    ):
        each, mean = ax.lines
        assert (each.get_label(), mean.get_label()) == (f"{label}: each step", f"{label}: running mean of 4 steps")
        expected = [
            0 if r.talk_seconds < 6 else 1 if r.talk_seconds <= 9 else 2 for r in sessions[participant][algorithm]
        ]
        assert np.asarray(each.get_ydata()).tolist() == expected
        assert np.asarray(each.get_xdata()).tolist() == list(range(1, 81))
        # the running mean by hand: the mean of the last 4 scores (of fewer at the start)
        by_hand = [np.mean(expected[max(0, i - 3) : i + 1]) for i in range(80)]
        assert np.asarray(mean.get_ydata()) == pytest.approx(by_hand)
    assert panels[0].get_ylabel() == "P01" and panels[2].get_ylabel() == "P02"
    assert [ax.get_title() for ax in panels[:2]] == ["FRAC-Q-learning", "Q-learning"]
    # one legend, for the whole figure, naming both learners
    assert not any(ax.get_legend() for ax in figure.axes) and len(figure.legends) == 1
    assert [t.get_text() for t in figure.legends[0].get_texts()] == [
        "FRAC-Q-learning: each step",
        "FRAC-Q-learning: running mean of 4 steps",
        "Q-learning: each step",
        "Q-learning: running mean of 4 steps",
    ]


def test_questionnaire_figure_plots_means_and_sds():
    figure = figure_questionnaire(paper_results())
    interest, boredom = figure.axes
    assert [bar.get_height() for bar in interest.patches] == [2.17, 0.67]
    assert [bar.get_height() for bar in boredom.patches] == [1.17, -1.8]
    assert interest.get_title() == "interest (p = 0.09)" and boredom.get_title() == "boredom hardness (p < 0.01)"
    # the error bars span mean - SD .. mean + SD, and the figure says so; n under each bar
    segments = interest.collections[0].get_segments()
    assert [tuple(np.round(s[:, 1], 2)) for s in segments] == [(1.76, 2.58), (-1.08, 2.42)]
    assert [t.get_text() for t in interest.get_xticklabels()] == ["FRAC-Q\nn = 6", "Q\nn = 6"]
    assert interest.get_ylabel() == "answer (7-point scale, -3..+3)"
    assert figure.get_supxlabel() == "bars: mean; error bars: ±1 SD (sample SD); Welch's t-test"


def test_virtual_figures_plot_the_runs():
    result = run_virtual(VirtualConfig(participants=200, steps=50, algorithms=("frac", "q", "random"), seed=3))
    figure = figure_engagement(result)
    ax = figure.axes[0]
    assert [line.get_label() for line in ax.lines] == ["frac", "q", "random"]
    for line, name in zip(ax.lines, result.runs):
        assert np.array_equal(line.get_ydata(), result.runs[name].engagement_mean)
    for band, name in zip(ax.collections, result.runs):
        low, high = result.engagement_band(name)
        ys = band.get_paths()[0].vertices[:, 1]
        assert ys.min() == pytest.approx(low.min()) and ys.max() == pytest.approx(high.max())
    figure = figure_virtual_questionnaire(result)
    heights = [bar.get_height() for bar in figure.axes[0].patches]
    assert heights == pytest.approx([result.runs[n].interest.mean() for n in result.runs])
    assert [t.get_text() for t in figure.axes[0].get_xticklabels()] == [f"{n}\nn = 200" for n in result.runs]
    assert "error bars: ±1 SD (sample SD)" in figure.get_supxlabel()


def test_logs_are_found_in_any_layout_under_the_part_folder(tmp_path):
    """``manami up`` may keep its step log in a sub-folder of the part's folder."""
    run_offline_session("q", steps=12, seed=1, data_dir=tmp_path / "P04" / "B-q" / "learner")
    sessions = load_study_logs(tmp_path)
    assert list(sessions) == ["P04"] and len(sessions["P04"]["q"]) == 12


def test_a_learner_with_no_q_table_is_named_not_replayed() -> None:
    with pytest.raises(ValueError, match="the log: random keeps no Q-table"):
        replay_q_table([], "random", CATALOGUE)
