"""``manami virtual``: N simulated participants against several algorithms, all in NumPy arrays.

manami virtual --participants 10000 --steps 300 --algorithms frac,q,random,egreedy,ducb,recovering
manami virtual --repeat data/virtual/results.json      (the same run again, exactly)
manami virtual --person paper --participants 6 --steps 60   (the person fitted to the paper)
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from services.experiments.policies import POLICIES
from services.learner.registry import ALGORITHM_NAMES


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--participants", type=int, default=1000, help="simulated participants (default: 1000)")
    parser.add_argument("--steps", type=int, default=300, help="steps per session (default: 300)")
    parser.add_argument(
        "--algorithms",
        default=",".join(ALGORITHM_NAMES),  # virtual.DEFAULT_ALGORITHMS, which needs SciPy to import
        help=f"comma-separated, from {', '.join(POLICIES)} (default: all)",
    )
    parser.add_argument("--seed", type=int, default=0, help="master seed (default: 0)")
    parser.add_argument(
        "--same-boredom",
        action="store_true",
        help="every participant with the default boredom rates (only preferences differ)",
    )
    parser.add_argument(
        "--answer-noise",
        type=float,
        default=None,
        help="SD of the questionnaire answer noise (default: 0.5, or the fitted person's)",
    )
    parser.add_argument(
        "--person",
        default="default",
        help="'default' (the built-in person, boredom rates varied per participant), 'paper' (fitted "
        "to the paper's questionnaire and Fig. 8: services/experiments/person-paper.json), or a JSON "
        "file of PersonParams",
    )
    parser.add_argument(
        "--repeat",
        metavar="JSON",
        help="run the config a results.json recorded (the same numbers again), or a config file "
        "(e.g. results.json's config with other learner or person parameters)",
    )
    parser.add_argument("--out", default="data/virtual", help="folder for tables and plots (default: data/virtual)")
    parser.add_argument("--no-plots", action="store_true")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
    from rich.table import Table

    from services.experiments.report import load_config, pair_rows, summary_rows, write_report
    from services.experiments.stats import format_p
    from services.experiments.virtual import VirtualConfig, run_virtual

    if args.repeat:
        config = load_config(args.repeat)
    else:
        from services.experiments.calibration import person_from_argument

        settings = {"vary_boredom": not args.same_boredom, "answer_noise": 0.5, **person_from_argument(args.person)}
        if args.answer_noise is not None:
            settings["answer_noise"] = args.answer_noise
        config = VirtualConfig(
            participants=args.participants,
            steps=args.steps,
            seed=args.seed,
            algorithms=tuple(a.strip() for a in args.algorithms.split(",") if a.strip()),
            **settings,
        )
    console = Console(stderr=True)
    with Progress(
        TextColumn("{task.description:>10}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=console,
        disable=args.quiet,
        transient=False,
    ) as progress:
        tasks = {name: progress.add_task(name, total=config.steps) for name in config.algorithms}
        every = max(1, config.steps // 100)

        def on_step(name: str, step: int) -> None:
            if step % every == 0 or step == config.steps:
                progress.update(tasks[name], completed=step)

        result = run_virtual(config, on_step=on_step)
    out = Path(args.out)
    written = write_report(result, out, argv=sys.argv)
    if not args.no_plots:
        from services.experiments.figures import figure_engagement, figure_virtual_questionnaire

        figure_engagement(result, out / "engagement.png")
        figure_virtual_questionnaire(result, out / "questionnaire.png")
        written += [out / "engagement.png", out / "questionnaire.png"]
    table = Table(title=f"{config.participants} participants x {config.steps} steps, seed {config.seed}")
    for column in ("algorithm", "engagement [95% CI]", "reward", "interest", "boredom hardness", "forgets", "time"):
        table.add_column(column, justify="left" if column == "algorithm" else "right")
    for r in summary_rows(result):
        table.add_row(
            r["algorithm"],
            f"{r['engagement']:.3f} [{r['engagement_low']:.3f}, {r['engagement_high']:.3f}]",
            f"{r['reward']:+.2f}",
            f"{r['interest_mean']:+.2f} ± {r['interest_sd']:.2f}",
            f"{r['boredom_hardness_mean']:+.2f} ± {r['boredom_hardness_sd']:.2f}",
            f"{r['forgets']:.2f}",
            f"{r['seconds']:.2f} s",
        )
    out_console = Console(width=120)
    out_console.print(table)
    first = config.algorithms[0]
    pairs = Table(title=f"{first} against each other algorithm (Welch's t-test, Hedges' g)")
    for column in ("vs", "interest p", "g", "boredom hardness p", "g", "engagement p", "g"):
        pairs.add_column(column, justify="right")
    by_pair: dict[str, dict[str, dict[str, Any]]] = {}
    for r in pair_rows(result):
        if r["a"] == first:
            by_pair.setdefault(r["b"], {})[r["metric"]] = r
    for other, metrics in by_pair.items():
        cells = []
        for metric in ("interest", "boredom_hardness", "mean_engagement"):
            cells += [format_p(metrics[metric]["p"]), f"{metrics[metric]['hedges_g']:+.2f}"]
        pairs.add_row(other, *cells)
    if by_pair:
        out_console.print(pairs)
    print("wrote " + ", ".join(str(p) for p in written))
    return 0
