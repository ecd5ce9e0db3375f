"""The paper's figures as PNG files (Matplotlib, no display needed), and the virtual experiment's plots.

Each ``figure_*`` function returns the Matplotlib ``Figure`` (its axes hold the arrays plotted) and
writes it when given a path. Figures are built on ``matplotlib.figure.Figure`` directly, so nothing
touches pyplot's global state or needs a display.

- Fig. 7, Q-table heatmaps: the Q-table each session ended with, replayed from its step log through
  the learner's own update (``replay_q_table``), states by categories (FRAC) and states by actions (Q).
- Fig. 8, talk score per step (nSpeak): ``talk_score`` of each step's talk length, per session.
- Fig. 5 and 6, the questionnaire: mean +- SD per algorithm with Welch's p.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from protocol.catalogue import Catalogue, load_catalogue
from protocol.messages import StepRecord
from services.experiments.analysis import QUESTION_NAMES, QuestionResult
from services.experiments.questionnaire import PARTS
from services.experiments.runners import step_logs
from services.experiments.stats import format_p
from services.learner.algorithms import Choice, make_learner
from services.learner.params import LearnerParams
from services.learner.scoring import STATE_NAMES, talk_score
from services.learner.steplog import read_steps

ALGORITHM_NAMES = {"frac": "FRAC-Q-learning", "q": "Q-learning"}
COLOURS = {"frac": "tab:orange", "q": "tab:blue"}


def replay_q_table(records: Iterable[StepRecord], algorithm: str, catalogue: Catalogue | None = None,
                   params: LearnerParams | None = None, source: str = "the log") -> np.ndarray:
    """The Q-table after the logged steps, recomputed with the learner's ``learn`` (4 x columns)."""
    catalogue = catalogue or load_catalogue()
    learner = make_learner(algorithm, catalogue=catalogue, params=params, seed=0)
    for record in records:
        if record.algorithm != algorithm:
            raise ValueError(f"{source}: step {record.step} is from {record.algorithm!r}, not {algorithm!r}")
        try:
            column = record.category if algorithm == "frac" else catalogue.index_of[record.action]
        except KeyError:
            raise ValueError(f"{source}: step {record.step}: action {record.action!r} is not in {catalogue.source}") from None
        choice = Choice(category=record.category, action=record.action, column=column, rank=0)
        outcome = learner.learn(record.state, choice, record.reward, record.next_state)
        if outcome.forgot != record.forgot:
            raise ValueError(
                f"{source}: step {record.step}: the log says forgot={record.forgot}, the learner's rules say "
                f"{outcome.forgot}; was it run with other learner parameters?"
            )
    return learner.q


def talk_scores(records: Iterable[StepRecord]) -> np.ndarray:
    """nSpeak per step: the talk score (0, 1, 2) of each step."""
    return np.array([talk_score(r.talk_seconds) for r in records], dtype=np.int64)


def load_study_logs(study: str | os.PathLike[str]) -> dict[str, dict[str, list[StepRecord]]]:
    """participant -> algorithm -> the steps of that part, from every part folder that has a step log."""
    folder = Path(study)
    if not folder.is_dir():
        raise ValueError(f"{folder}: no such study folder")
    sessions: dict[str, dict[str, list[StepRecord]]] = {}
    for participant in sorted(p for p in folder.iterdir() if p.is_dir()):
        for part, algorithm in PARTS.items():
            logs = step_logs(participant / f"{part}-{algorithm}")
            if logs:
                sessions.setdefault(participant.name, {})[algorithm] = [r for log in logs for r in read_steps(log)]
    return sessions


def _save(figure: Figure, path: str | os.PathLike[str] | None, dpi: int) -> Figure:
    if path is not None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        figure.savefig(path, dpi=dpi)
    return figure


def figure_q_tables(tables: dict[str, dict[str, np.ndarray]], catalogue: Catalogue | None = None,
                    path: str | os.PathLike[str] | None = None, dpi: int = 90) -> Figure:
    """Fig. 7: one row per participant; FRAC's 4 x categories and Q-learning's 4 x actions heatmaps."""
    catalogue = catalogue or load_catalogue()
    rows = max(1, len(tables))
    figure = Figure(figsize=(11, 1.9 * rows + 0.6), layout="constrained")
    grid = figure.add_gridspec(rows, 2, width_ratios=[1, 4])
    for row, (participant, by_algorithm) in enumerate(tables.items()):
        for col, algorithm in enumerate(("frac", "q")):
            ax = figure.add_subplot(grid[row, col])
            table = by_algorithm.get(algorithm)
            if table is None:
                ax.set_axis_off()
                ax.set_title(f"{participant} {ALGORITHM_NAMES[algorithm]}: no data", fontsize=8)
                continue
            limit = max(float(np.abs(table).max()), 1e-9)  # symmetric, so untrained 0 is the middle colour
            image = ax.imshow(table, aspect="auto", cmap="RdBu_r", vmin=-limit, vmax=limit, origin="upper")
            ax.set_yticks(range(len(STATE_NAMES)), [str(s) for s in range(len(STATE_NAMES))], fontsize=7)
            ax.set_ylabel("state $S_t$", fontsize=8)
            if algorithm == "frac":
                ax.set_xticks(range(catalogue.n_categories), catalogue.categories, fontsize=6, rotation=30)
            else:
                ax.set_xticks(range(0, catalogue.n_actions, 5), [str(i) for i in range(0, catalogue.n_actions, 5)],
                              fontsize=6)
                ax.set_xlabel("action", fontsize=8)
            ax.set_title(f"{participant} {ALGORITHM_NAMES[algorithm]}", fontsize=8)
            figure.colorbar(image, ax=ax, pad=0.01).ax.tick_params(labelsize=6)
    return _save(figure, path, dpi)


def figure_talk(scores: dict[str, dict[str, np.ndarray]], path: str | os.PathLike[str] | None = None,
                dpi: int = 90) -> Figure:
    """Fig. 8: talk score (nSpeak) per step, one panel per participant, a line per algorithm."""
    rows = max(1, len(scores))
    figure = Figure(figsize=(8, 1.5 * rows + 0.6), layout="constrained")
    axes = figure.subplots(rows, 1, squeeze=False, sharex=True)[:, 0]
    for ax, (participant, by_algorithm) in zip(axes, scores.items()):
        for algorithm in ("frac", "q"):
            if algorithm in by_algorithm:
                y = by_algorithm[algorithm]
                ax.plot(np.arange(1, len(y) + 1), y, drawstyle="steps-mid", color=COLOURS[algorithm],
                        label=ALGORITHM_NAMES[algorithm], linewidth=1)
        ax.set_ylim(-0.2, 2.2)
        ax.set_yticks([0, 1, 2])
        ax.set_ylabel(participant, fontsize=8)
    axes[0].legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("step")
    figure.suptitle("talk score (nSpeak) per step", fontsize=9)
    return _save(figure, path, dpi)


def figure_questionnaire(results: list[QuestionResult], path: str | os.PathLike[str] | None = None,
                         dpi: int = 90) -> Figure:
    """Fig. 5 and 6: interest and boredom hardness, mean +- SD per algorithm, with Welch's p."""
    figure = Figure(figsize=(6, 2.8), layout="constrained")
    axes = figure.subplots(1, len(results), squeeze=False)[0]
    for ax, result in zip(axes, results):
        t = result.test
        ax.bar([0, 1], [t.mean_a, t.mean_b], yerr=[t.sd_a, t.sd_b], capsize=4,
               color=[COLOURS["frac"], COLOURS["q"]])
        ax.set_xticks([0, 1], ["FRAC-Q", "Q"])
        ax.set_ylim(-3.5, 3.5)
        ax.axhline(0, color="black", linewidth=0.5)
        ax.set_title(f"{QUESTION_NAMES[result.question]} ({format_p(t.p)})", fontsize=9)
    return _save(figure, path, dpi)


def figure_engagement(result, path: str | os.PathLike[str] | None = None, dpi: int = 90) -> Figure:
    """Virtual experiment: mean engagement per step with its 95% confidence band, per algorithm."""
    figure = Figure(figsize=(8, 3.6), layout="constrained")
    ax = figure.subplots()
    for name, run in result.runs.items():
        x = np.arange(1, len(run.engagement_mean) + 1)
        low, high = result.engagement_band(name)
        ax.fill_between(x, low, high, alpha=0.25, linewidth=0)
        ax.plot(x, run.engagement_mean, label=name, linewidth=1)
    ax.set_xlabel("step")
    ax.set_ylabel("mean engagement")
    ax.set_title(f"{result.config.participants} simulated participants, 95% confidence bands", fontsize=9)
    ax.legend(fontsize=7, ncols=3)
    return _save(figure, path, dpi)


def figure_virtual_questionnaire(result, path: str | os.PathLike[str] | None = None, dpi: int = 90) -> Figure:
    """Virtual experiment: simulated interest and boredom hardness per algorithm, mean +- SD."""
    names = list(result.runs)
    figure = Figure(figsize=(8, 2.8), layout="constrained")
    axes = figure.subplots(1, 2)
    for ax, question in zip(axes, ("interest", "boredom_hardness")):
        answers = [result.runs[n].answers(question) for n in names]
        ax.bar(range(len(names)), [a.mean() for a in answers], yerr=[a.std(ddof=1) for a in answers], capsize=3)
        ax.set_xticks(range(len(names)), names, fontsize=7, rotation=20)
        ax.set_ylim(-3.5, 3.5)
        ax.axhline(0, color="black", linewidth=0.5)
        ax.set_title(f"simulated {QUESTION_NAMES[question]}", fontsize=9)
    return _save(figure, path, dpi)
