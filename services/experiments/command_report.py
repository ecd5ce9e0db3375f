"""``manami report STUDY``: one self-contained HTML file of a study, to send to a co-author.

    manami report data/study [--out data/study/report.html] [--config manami.toml]

The design, the participants, Figs. 7 and 8, the Welch table with effect sizes and the power the
study had, degraded steps and restarts per part, manami's version and config. Figures are embedded
(data URIs): the one file is the whole report; print it to PDF from a browser.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from services.common.private_files import write_private
from services.experiments.encryption import add_keys_argument, use_keys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("study", metavar="STUDY", help="the study folder (manami experiment's --study)")
    add_keys_argument(parser)
    parser.add_argument("--out", help="the HTML file to write (default: STUDY/report.html)")
    parser.add_argument("--config", help="the manami config the study ran with (shown in the report)")


def run(args: argparse.Namespace) -> int:
    use_keys(args.keys)
    from services.experiments.report import study_report_html

    html = study_report_html(args.study, args.config)
    out = Path(args.out or Path(args.study) / "report.html")
    write_private(out, html)
    print(f"wrote {out} ({len(html) // 1024} KiB)")
    return 0
