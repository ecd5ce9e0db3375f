"""``manami sim``: one simulated participant against any registered algorithm, in one process.

``--algorithm ducb,frac`` compares: each algorithm meets the same person (the same seed), fresh,
one after the other, with its own step log and state in the same folder.
"""

from __future__ import annotations

import argparse

from services.learner.registry import algorithm_help, algorithm_list
from services.sim.offline import run_offline_session


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--algorithm",
        type=algorithm_list,
        default=["frac"],
        metavar="NAME[,NAME...]",
        help=f"learner, or several to compare against the same person (default: frac): {algorithm_help()}",
    )
    parser.add_argument("--steps", type=int, default=30, help="interaction steps (default: 30)")
    parser.add_argument("--seed", type=int, default=0, help="learner seed; the person uses seed + 1 (default: 0)")
    parser.add_argument("--data", default="data/sim", help="folder for the step log and learner state")
    parser.add_argument(
        "--checkpoint-every",
        type=int,
        default=0,
        metavar="N",
        help="also save the learner state every N steps, not only at the end (default: 0, the end only;"
        " an offline session can be re-run from its seed)",
    )
    parser.add_argument("--durable", action="store_true", help="fsync the log and the state (crash-proof, slower)")
    parser.add_argument("--quiet", action="store_true", help="print only the summary")


def run(args: argparse.Namespace) -> int:
    for algorithm in args.algorithm:
        summary = run_offline_session(
            algorithm=algorithm,
            steps=args.steps,
            seed=args.seed,
            data_dir=args.data,
            checkpoint_every=args.checkpoint_every,
            durable=args.durable,
            on_step=None if args.quiet else print,
        )
        print(
            f"{summary.algorithm}: {summary.steps} steps in {summary.seconds:.3f} s, mean reward "
            f"{summary.mean_reward:+.2f}, mean talk {summary.mean_talk_seconds:.1f} s, forgot {summary.forgets}x; "
            f"log {summary.log_path}, state {summary.state_path}"
        )
    return 0
