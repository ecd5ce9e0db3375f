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
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.figure import Figure

from protocol.catalogue import Catalogue, load_catalogue
from protocol.messages import StepRecord
from services.common.private_files import open_private
from services.experiments.analysis import QUESTION_NAMES, QuestionResult
from services.experiments.design import PARTS
from services.experiments.runners import log_steps, step_logs
from services.experiments.stats import format_p
from services.learner.algorithms import Choice, TableLearner, make_learner
from services.learner.params import LearnerParams
from services.learner.scoring import STATE_NAMES, talk_score

if TYPE_CHECKING:
    from services.experiments.virtual import VirtualResult

ALGORITHM_NAMES = {"frac": "FRAC-Q-learning", "q": "Q-learning"}
COLOURS = {"frac": "tab:orange", "q": "tab:blue"}


def replay_q_table(
    records: Iterable[StepRecord],
    algorithm: str,
    catalogue: Catalogue | None = None,
    params: LearnerParams | None = None,
    source: str = "the log",
) -> np.ndarray:
    """The Q-table after the logged steps, recomputed with the learner's ``learn`` (4 x columns)."""
    catalogue = catalogue or load_catalogue()
    learner = make_learner(algorithm, catalogue=catalogue, params=params, seed=0)
    if not isinstance(learner, TableLearner):
        raise ValueError(f"{source}: {algorithm} keeps no Q-table (FRAC-Q-learning and Q-learning do)")
    for record in records:
        if record.algorithm != algorithm:
            raise ValueError(f"{source}: step {record.step} is from {record.algorithm!r}, not {algorithm!r}")
        try:
            column = record.category if algorithm == "frac" else catalogue.index_of[record.action]
        except KeyError:
            raise ValueError(
                f"{source}: step {record.step}: action {record.action!r} is not in {catalogue.source}"
            ) from None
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
                sessions.setdefault(participant.name, {})[algorithm] = [r for log in logs for r in log_steps(log)]
    return sessions


def _save(figure: Figure, path: str | os.PathLike[str] | None, dpi: int) -> Figure:
    if path is not None:
        with open_private(path, "wb") as handle:
            figure.savefig(handle, dpi=dpi, format=Path(path).suffix.lstrip(".") or None)
    return figure


def shared_limit(tables: Iterable[np.ndarray]) -> float:
    """One symmetric colour scale for every heatmap: the largest |Q| of them all (0 stays white)."""
    return max([float(np.abs(t).max()) for t in tables] + [1e-9])


def figure_q_tables(
    tables: dict[str, dict[str, np.ndarray]],
    catalogue: Catalogue | None = None,
    path: str | os.PathLike[str] | None = None,
    dpi: int = 90,
) -> Figure:
    """Fig. 7: one row per participant; FRAC's states x categories and Q-learning's states x actions,
    on one colour scale with one labelled colour bar. Q-learning's actions are named, grouped by
    category (boundaries drawn, the category named above its actions)."""
    catalogue = catalogue or load_catalogue()
    rows = max(1, len(tables))
    limit = shared_limit(t for by_algorithm in tables.values() for t in by_algorithm.values())
    figure = Figure(figsize=(13, 2.6 * rows + 1.2), layout="constrained")
    grid = figure.add_gridspec(rows, 2, width_ratios=[1, 5])
    image = None
    states = [f"{s} {name}" for s, name in enumerate(STATE_NAMES)]
    for row, (participant, by_algorithm) in enumerate(tables.items()):
        last_row = row == rows - 1
        for col, algorithm in enumerate(("frac", "q")):
            ax = figure.add_subplot(grid[row, col])
            table = by_algorithm.get(algorithm)
            if table is None:
                ax.set_axis_off()
                ax.set_title(f"{participant} {ALGORITHM_NAMES[algorithm]}: no data", fontsize=8)
                continue
            image = ax.imshow(table, aspect="auto", cmap="RdBu_r", vmin=-limit, vmax=limit, origin="upper")
            ax.set_yticks(
                range(len(STATE_NAMES)), states if col == 0 else [str(s) for s in range(len(STATE_NAMES))], fontsize=7
            )
            ax.set_ylabel("state $S_t$", fontsize=8)
            if algorithm == "frac":
                ax.set_xticks(range(catalogue.n_categories), catalogue.categories, fontsize=7, rotation=30, ha="right")
                ax.set_xlabel("category", fontsize=8)
            else:
                ax.set_xticks(range(catalogue.n_actions), [a.id for a in catalogue.actions], fontsize=5, rotation=90)
                ax.tick_params(axis="x", labelbottom=last_row, length=2)
                if last_row:
                    ax.set_xlabel("action (grouped by category)", fontsize=8)
                for first in (members[0] for members in catalogue.actions_in[1:]):
                    ax.axvline(first - 0.5, color="black", linewidth=0.8)
                top = ax.secondary_xaxis("top")
                centres = [(members[0] + members[-1]) / 2 for members in catalogue.actions_in]
                top.set_xticks(centres, catalogue.categories, fontsize=7)
                top.tick_params(length=0)
            ax.set_title(f"{participant} {ALGORITHM_NAMES[algorithm]}", fontsize=8, loc="left")
    if image is not None:
        bar = figure.colorbar(image, ax=figure.axes, shrink=0.8, pad=0.01, aspect=30)
        bar.set_label("Q-value (one scale for every panel; 0, white: never updated)", fontsize=8)
        bar.ax.tick_params(labelsize=7)
    return _save(figure, path, dpi)


def running_mean(values: np.ndarray, window: int) -> np.ndarray:
    """The mean of the last ``window`` values at each step (fewer at the start)."""
    sums = np.cumsum(np.asarray(values, dtype=float))
    counts = np.minimum(np.arange(1, len(sums) + 1), window)
    shifted = np.concatenate([np.zeros(window), sums])[: len(sums)]
    means: np.ndarray = (sums - shifted) / counts
    return means


def figure_talk(
    scores: dict[str, dict[str, np.ndarray]],
    path: str | os.PathLike[str] | None = None,
    dpi: int = 90,
    window: int = 10,
) -> Figure:
    """Fig. 8: talk score (nSpeak) per step: a row per participant, a panel per learner (FRAC-Q left,
    Q right), each step's score as a light step line and its running mean of ``window`` steps in
    bold; one legend for the figure."""
    rows = max(1, len(scores))
    figure = Figure(figsize=(10, 1.5 * rows + 1.0), layout="constrained")
    axes = figure.subplots(rows, 2, squeeze=False, sharex=True, sharey=True)
    for row, (participant, by_algorithm) in enumerate(scores.items()):
        for col, algorithm in enumerate(("frac", "q")):
            ax = axes[row, col]
            if algorithm in by_algorithm:
                y = by_algorithm[algorithm]
                x = np.arange(1, len(y) + 1)
                ax.plot(
                    x,
                    y,
                    drawstyle="steps-mid",
                    color=COLOURS[algorithm],
                    alpha=0.35,
                    linewidth=0.8,
                    label=f"{ALGORITHM_NAMES[algorithm]}: each step",
                )
                ax.plot(
                    x,
                    running_mean(y, window),
                    color=COLOURS[algorithm],
                    linewidth=2,
                    label=f"{ALGORITHM_NAMES[algorithm]}: running mean of {window} steps",
                )
            ax.set_ylim(-0.2, 2.2)
            ax.set_yticks([0, 1, 2])
            ax.grid(axis="y", linewidth=0.3)
            if col == 0:
                ax.set_ylabel(participant, fontsize=8)
            if row == 0:
                ax.set_title(ALGORITHM_NAMES[algorithm], fontsize=9)
    for ax in axes[-1]:
        ax.set_xlabel("step")
    handles = [h for ax in axes[0] for h in ax.get_lines()]
    figure.legend(
        handles=handles,
        labels=[h.get_label() for h in handles],
        loc="outside upper center",
        ncols=4,
        fontsize=7,
        frameon=False,
    )
    figure.supylabel("talk score (nSpeak: 0, 1, 2)", fontsize=8)
    return _save(figure, path, dpi)


ERROR_BARS = "bars: mean; error bars: ±1 SD (sample SD)"


def figure_questionnaire(
    results: list[QuestionResult], path: str | os.PathLike[str] | None = None, dpi: int = 90
) -> Figure:
    """Fig. 5 and 6: interest and boredom hardness, mean and SD per algorithm with n, and Welch's p."""
    figure = Figure(figsize=(6.4, 3.2), layout="constrained")
    axes = figure.subplots(1, len(results), squeeze=False)[0]
    for ax, result in zip(axes, results):
        t = result.test
        ax.bar([0, 1], [t.mean_a, t.mean_b], yerr=[t.sd_a, t.sd_b], capsize=4, color=[COLOURS["frac"], COLOURS["q"]])
        ax.set_xticks([0, 1], [f"FRAC-Q\nn = {t.n_a}", f"Q\nn = {t.n_b}"], fontsize=8)
        ax.set_ylim(-3.5, 3.5)
        ax.set_ylabel("answer (7-point scale, -3..+3)", fontsize=8)
        ax.axhline(0, color="black", linewidth=0.5)
        ax.set_title(f"{QUESTION_NAMES[result.question]} ({format_p(t.p)})", fontsize=9)
    figure.supxlabel(f"{ERROR_BARS}; Welch's t-test", fontsize=7)
    return _save(figure, path, dpi)


def figure_engagement(result: VirtualResult, path: str | os.PathLike[str] | None = None, dpi: int = 90) -> Figure:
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


def figure_virtual_questionnaire(
    result: VirtualResult, path: str | os.PathLike[str] | None = None, dpi: int = 90
) -> Figure:
    """Virtual experiment: simulated interest and boredom hardness per algorithm, mean +- SD."""
    names = list(result.runs)
    figure = Figure(figsize=(8, 2.8), layout="constrained")
    axes = figure.subplots(1, 2)
    for ax, question in zip(axes, ("interest", "boredom_hardness")):
        answers = [result.runs[n].answers(question) for n in names]
        ax.bar(range(len(names)), [a.mean() for a in answers], yerr=[a.std(ddof=1) for a in answers], capsize=3)
        ax.set_xticks(range(len(names)), [f"{n}\nn = {len(a)}" for n, a in zip(names, answers)], fontsize=7)
        ax.set_ylim(-3.5, 3.5)
        ax.set_ylabel("answer (-3..+3)", fontsize=8)
        ax.axhline(0, color="black", linewidth=0.5)
        ax.set_title(f"simulated {QUESTION_NAMES[question]}", fontsize=9)
    figure.supxlabel(f"{ERROR_BARS}; n simulated participants per algorithm", fontsize=7)
    return _save(figure, path, dpi)
