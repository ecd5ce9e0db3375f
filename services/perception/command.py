"""``manami perception eval DIR``: talk and face finding measured on labelled recordings and photographs.

manami perception eval DIR [--out FILE.png] [--json] [--calibration-seconds 2] [--vad-threshold 0.5]
                           [--threshold-factor 4]

The layout of DIR and what is measured: services/perception/evaluation.py.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    actions = parser.add_subparsers(dest="perception_action", required=True, metavar="ACTION")
    evaluate = actions.add_parser(
        "eval",
        help="talk detection, talk scores, faces and emotions against your labels, per condition",
        description="Measure the robot's talk detectors (Silero VAD, the energy rule) and face detectors "
        "(YuNet, Haar, with the light emotion model) on labelled recordings and photographs: DIR/CONDITION/"
        "NAME.wav with NAME.rttm or NAME.txt ('start end' a line), and DIR/CONDITION/LABEL/*.png|jpg, LABEL "
        "an emotion or no_face. Prints a table and writes a plot.",
    )
    evaluate.add_argument("folder", metavar="DIR", help="the labelled set: a folder per condition")
    evaluate.add_argument("--out", help="the plot's PNG file (default: DIR/perception-eval.png)")
    evaluate.add_argument("--json", action="store_true", help="print the results as JSON instead of the table")
    evaluate.add_argument(
        "--calibration-seconds",
        type=float,
        default=2.0,
        help="each recording's start with nobody talking: the energy rule's ambient sound (default 2)",
    )
    evaluate.add_argument("--vad-threshold", type=float, default=0.5, help="Silero VAD's threshold (default 0.5)")
    evaluate.add_argument(
        "--threshold-factor", type=float, default=4.0, help="the energy rule's factor over the ambient (default 4)"
    )


def run(args: argparse.Namespace) -> int:
    from services.perception.evaluation import PLOT, Settings, as_json, evaluate, figure, find_conditions, table

    if not args.calibration_seconds > 0:
        raise ValueError(f"--calibration-seconds must be more than 0, not {args.calibration_seconds:g}")
    settings = Settings(args.calibration_seconds, args.vad_threshold, args.threshold_factor)
    results = evaluate(find_conditions(args.folder), settings)
    out = Path(args.out) if args.out else Path(args.folder) / PLOT
    figure(results, path=out)
    if args.json:
        print(json.dumps({**as_json(results, settings), "plot": str(out)}, indent=2))
    else:
        print(table(results))
        print(f"wrote {out}")
    return 0
