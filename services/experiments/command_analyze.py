"""``manami analyze``: the paper's Welch tests on a study's questionnaire, as Markdown, CSV and a figure.

manami analyze [--study data/study] [--out DIR]
manami analyze --paper        (the paper's own summary statistics, n = 6 per group)
"""

from __future__ import annotations

import argparse
from pathlib import Path

from services.experiments.encryption import add_keys_argument, use_keys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--study", default="data/study", help="study folder (default: data/study)")
    add_keys_argument(parser)
    parser.add_argument(
        "--out",
        help="where to write analysis.md, analysis.csv and analysis-questionnaire.png "
        "(default: the study folder; with --paper: data/analysis)",
    )
    parser.add_argument(
        "--paper",
        action="store_true",
        help="analyse the paper's reported means and SDs instead of a study (writes paper.md, "
        "paper.csv and paper-questionnaire.png into --out, default data/analysis)",
    )
    parser.add_argument("--no-figure", action="store_true", help="only the tables")


def run(args: argparse.Namespace) -> int:
    use_keys(args.keys)
    # here, not at the top: --help works without the experiments extra (SciPy, Matplotlib)
    from services.experiments.analysis import analyze, markdown_table, paper_results, write_tables
    from services.experiments.questionnaire import FILE_NAME, study_answers

    if args.paper:
        results, title, stem = (
            paper_results(),
            "The paper's results, from its summary statistics (n = 6 per group)",
            "paper",
        )
    else:
        answers = study_answers(args.study)
        if not answers:
            raise ValueError(f"{Path(args.study) / FILE_NAME}: no answers recorded yet")
        results, title, stem = analyze(answers), f"Questionnaire of {args.study}", "analysis"
    out = Path(args.out or (args.study if not args.paper else "data/analysis"))
    md, table = write_tables(results, out, f"## {title}", stem)
    print(markdown_table(results), end="")
    written = [md, table]
    if not args.no_figure:
        from services.experiments.figures import figure_questionnaire

        figure = out / f"{stem}-questionnaire.png"
        figure_questionnaire(results, figure)
        written.append(figure)
    print("wrote " + ", ".join(str(p) for p in written))
    return 0
