"""``manami figures``: the paper's Fig. 7 (Q-table heatmaps) and Fig. 8 (talk score per step) from a study.

manami figures [--study data/study] [--out data/study/figures]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from services.experiments.encryption import add_keys_argument, use_keys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--study", default="data/study", help="study folder (default: data/study)")
    add_keys_argument(parser)
    parser.add_argument("--out", help="folder for the PNG files (default: STUDY/figures)")


def run(args: argparse.Namespace) -> int:
    use_keys(args.keys)
    # here, not at the top: --help works without the experiments extra (Matplotlib)
    from services.experiments.figures import figure_q_tables, figure_talk, load_study_logs, replay_q_table, talk_scores

    sessions = load_study_logs(args.study)
    if not sessions:
        raise ValueError(f"{args.study}: no part folder holds a step log yet (run `manami experiment run` first)")
    tables = {
        participant: {
            algorithm: replay_q_table(records, algorithm, source=f"{args.study}/{participant}/{algorithm}")
            for algorithm, records in parts.items()
        }
        for participant, parts in sessions.items()
    }
    scores = {participant: {a: talk_scores(r) for a, r in parts.items()} for participant, parts in sessions.items()}
    out = Path(args.out or Path(args.study) / "figures")
    fig7, fig8 = out / "fig7-q-tables.png", out / "fig8-talk.png"
    figure_q_tables(tables, path=fig7)
    figure_talk(scores, path=fig8)
    for participant, parts in scores.items():
        print(
            f"{participant}: "
            + ", ".join(f"{a} {len(s)} steps, mean talk score {s.mean():.2f}" for a, s in parts.items())
        )
    print(f"wrote {fig7}, {fig8}")
    return 0
