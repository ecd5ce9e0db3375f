"""The paper's analysis (section 2.2.3): per question, FRAC-Q against Q-learning with Welch's t-test.

Reported as the paper reports it: mean +- SD (sample SD) per algorithm, and p; with t, the Welch
degrees of freedom and the effect sizes beside them. ``PAPER`` holds the paper's own summary
statistics (section 3), from which ``paper_results`` reproduces its p-values.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import msgspec

from services.common.private_files import write_private

from services.experiments.questionnaire import QUESTIONS, Answer
from services.experiments.stats import Welch, format_p, welch, welch_from_stats

QUESTION_NAMES = {"interest": "interest", "boredom_hardness": "boredom hardness"}


class QuestionResult(msgspec.Struct, frozen=True):
    """FRAC (a) against Q-learning (b) on one question."""

    question: str
    test: Welch


#: the paper's results (n = 6 per group): (mean, SD) of FRAC-Q-learning and of Q-learning
PAPER: dict[str, tuple[tuple[float, float], tuple[float, float]]] = {
    "interest": ((2.17, 0.41), (0.67, 1.75)),
    "boredom_hardness": ((1.17, 1.72), (-1.8, 0.98)),
}
PAPER_N = 6


def paper_results() -> list[QuestionResult]:
    return [
        QuestionResult(question, welch_from_stats(fa[0], fa[1], PAPER_N, qb[0], qb[1], PAPER_N))
        for question, (fa, qb) in PAPER.items()
    ]


def analyze(answers: list[Answer]) -> list[QuestionResult]:
    """Welch's test per question between the FRAC answers and the Q-learning answers."""
    results = []
    for question in QUESTIONS:
        frac = [getattr(a, question) for a in answers if a.algorithm == "frac"]
        q = [getattr(a, question) for a in answers if a.algorithm == "q"]
        if len(frac) < 2 or len(q) < 2:
            raise ValueError(
                f"{question}: {len(frac)} FRAC and {len(q)} Q-learning answers; Welch's test needs 2 or more of each"
            )
        results.append(QuestionResult(question, welch(frac, q)))
    return results


def _fmt(x: float, digits: int = 2) -> str:
    return "nan" if math.isnan(x) else f"{x:.{digits}f}"


def markdown_table(results: list[QuestionResult], title: str = "") -> str:
    lines = [f"{title}\n" if title else ""]
    lines.append("| question | FRAC-Q-learning | Q-learning | t | df | p | Cohen's d | Hedges' g |")
    lines.append("|---|---|---|---|---|---|---|---|")
    for r in results:
        t = r.test
        lines.append(
            f"| {QUESTION_NAMES[r.question]} | {t.mean_a:.2f} ± {t.sd_a:.2f} (n={t.n_a}) "
            f"| {t.mean_b:.2f} ± {t.sd_b:.2f} (n={t.n_b}) | {_fmt(t.t)} | {_fmt(t.df)} "
            f"| {format_p(t.p)} ({_fmt(t.p, 4)}) | {_fmt(t.cohens_d)} | {_fmt(t.hedges_g)} |"
        )
    lines.append("")
    lines.append("Welch's t-test (unequal variances), two-sided; ± is the sample standard deviation.")
    return "\n".join(lines).lstrip("\n") + "\n"


CSV_COLUMNS = (
    "question",
    "frac_mean",
    "frac_sd",
    "frac_n",
    "q_mean",
    "q_sd",
    "q_n",
    "t",
    "df",
    "p",
    "cohens_d",
    "hedges_g",
)


def csv_table(results: list[QuestionResult]) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    for r in results:
        t = r.test
        writer.writerow(
            [
                r.question,
                repr(t.mean_a),
                repr(t.sd_a),
                t.n_a,
                repr(t.mean_b),
                repr(t.sd_b),
                t.n_b,
                repr(t.t),
                repr(t.df),
                repr(t.p),
                repr(t.cohens_d),
                repr(t.hedges_g),
            ]
        )
    return buffer.getvalue()


def write_tables(
    results: list[QuestionResult], out: Path, title: str = "", stem: str = "analysis"
) -> tuple[Path, Path]:
    md = write_private(out / f"{stem}.md", markdown_table(results, title))
    return md, write_private(out / f"{stem}.csv", csv_table(results))
