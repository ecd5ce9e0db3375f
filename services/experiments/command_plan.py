"""``manami plan``: participants per group for a replication, from the power of Welch's test.

manami plan --paper                        (the paper's effects: interest d 1.18, boredom hardness d 2.12)
manami plan --study data/study             (a completed study's questionnaire)
manami plan --virtual data/virtual/results.json
manami plan --paper --simulate [--sizes 3,6,10,20] [--studies 200] [--person paper]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING

from services.common.private_files import private_folder, write_private
from services.experiments.encryption import add_keys_argument, use_keys

if TYPE_CHECKING:
    from services.experiments.power import Effect

DEFAULT_SIZES = "3,4,6,8,10,12,15,20,25,30"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--paper", action="store_true", help="the paper's effects (n = 6 per group)")
    source.add_argument("--study", metavar="DIR", help="a completed study's questionnaire (manami experiment)")
    source.add_argument("--virtual", metavar="JSON", help="a virtual study's results.json (manami virtual)")
    add_keys_argument(parser)  # with --study: an encrypted study's
    parser.add_argument("--power", type=float, default=0.8, help="the power wanted (default: 0.8)")
    parser.add_argument("--alpha", type=float, default=0.05, help="two-sided significance level (default: 0.05)")
    parser.add_argument(
        "--simulate",
        action="store_true",
        help="also the power by simulation: virtual studies of N + N simulated people, as a plot",
    )
    parser.add_argument(
        "--sizes", default=DEFAULT_SIZES, help=f"with --simulate: the N to try (default: {DEFAULT_SIZES})"
    )
    parser.add_argument(
        "--studies", type=int, default=200, help="with --simulate: virtual studies per N (default: 200)"
    )
    parser.add_argument("--steps", type=int, default=60, help="with --simulate: steps per session (default: 60)")
    parser.add_argument(
        "--person",
        default="paper",
        help="with --simulate: 'paper' (calibrated), 'default', or a JSON file of PersonParams (default: paper)",
    )
    parser.add_argument("--seed", type=int, default=0, help="with --simulate: master seed (default: 0)")
    parser.add_argument(
        "--out",
        help="folder for plan.md and the plot (default: one per source, so one plan does not replace"
        " another's: data/plan/paper, data/plan/study-NAME, data/plan/virtual-NAME)",
    )


def default_out(args: argparse.Namespace) -> Path:
    """The folder a plan goes to without --out: its source's own, under data/plan."""
    if args.paper:
        return Path("data/plan/paper")
    if args.study:
        return Path("data/plan") / f"study-{Path(args.study).resolve().name}"
    source = Path(args.virtual).resolve()  # data/virtual/results.json: virtual-virtual
    return Path("data/plan") / f"virtual-{source.parent.name if source.name == 'results.json' else source.stem}"


def virtual_effects(path: str) -> list[Effect]:
    """The FRAC against Q-learning effects of a virtual study's results.json."""
    from services.experiments.power import Effect
    from services.experiments.stats import cohens_d

    file = Path(path)
    try:
        record = json.loads(file.read_text(encoding="utf-8"))
        rows = {row["algorithm"]: row for row in record["summary"]}
        n = int(record["config"]["participants"])
        frac, q = rows["frac"], rows["q"]
    except OSError as exc:
        raise ValueError(f"{file}: cannot read it: {exc.strerror}") from None
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise ValueError(f"{file}: not a results.json of a virtual study with frac and q ({exc!r})") from None
    effects = []
    for question in ("interest", "boredom_hardness"):
        ma, sa, mb, sb = (float(r[f"{question}_{k}"]) for r in (frac, q) for k in ("mean", "sd"))
        effects.append(
            Effect(
                question=question, mean_a=ma, sd_a=sa, mean_b=mb, sd_b=sb, n=n, cohens_d=cohens_d(ma, sa, n, mb, sb, n)
            )
        )
    return effects


def run(args: argparse.Namespace) -> int:
    use_keys(args.keys)
    # here, not at the top: --help works without the experiments extra (SciPy)
    from services.experiments.power import effects_from_results, markdown_plan, paper_effects, plan

    if args.paper:
        effects, source = paper_effects(), "the paper (6 + 6)"
    elif args.study:
        from services.experiments.analysis import analyze
        from services.experiments.questionnaire import study_answers

        answers = study_answers(args.study)
        if not answers:
            raise ValueError(f"{args.study}: no questionnaire answers recorded yet")
        effects, source = effects_from_results(analyze(answers)), args.study
    else:
        effects, source = virtual_effects(args.virtual), args.virtual
    rows = plan(effects, args.power, args.alpha)
    text = markdown_plan(rows, args.power, args.alpha, source)
    out = private_folder(args.out if args.out else default_out(args))
    written = [out / "plan.md"]
    if args.simulate:
        from services.experiments.analysis import QUESTION_NAMES
        from services.experiments.calibration import person_from_argument
        from services.experiments.power import figure_power, simulated_power, virtual_answers
        from services.experiments.virtual import VirtualConfig

        sizes = [int(s) for s in args.sizes.split(",") if s.strip()]
        config = VirtualConfig(participants=2, steps=args.steps, seed=args.seed, **person_from_argument(args.person))
        result = simulated_power(virtual_answers(config), sizes, args.studies, args.alpha)
        text += (
            f"\n## Power by simulation ({args.studies} virtual studies of N + N, person {args.person}, "
            f"{args.steps} steps)\n\n| N | "
            + " | ".join(QUESTION_NAMES.get(q, q) for q in result.power)
            + " |\n|---|"
            + "---|" * len(result.power)
            + "\n"
        )
        for i, n in enumerate(result.sizes):
            text += f"| {n} | " + " | ".join(f"{v[i]:.2f}" for v in result.power.values()) + " |\n"
        figure_power(result, rows, out / "plan-power.png")
        written.append(out / "plan-power.png")
    write_private(out / "plan.md", text)
    print(text, end="")
    print("wrote " + ", ".join(str(p) for p in written))
    return 0
