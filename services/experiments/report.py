"""Reports: a virtual experiment's results as tables (Markdown, CSV) and a JSON record that repeats the run;
a study as one self-contained HTML file (``study_report_html``, ``manami report``)."""

from __future__ import annotations

import csv
import io
import json
import math
import platform
import sys
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any

import msgspec
import numpy as np

from services.common.private_files import write_private

from services.experiments.stats import format_p, mean_interval
from services.experiments.virtual import VirtualConfig, VirtualResult

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from protocol.messages import StepRecord
    from services.experiments.study import SessionRecord

SUMMARY_COLUMNS = (
    "algorithm",
    "engagement",
    "engagement_low",
    "engagement_high",
    "reward",
    "interest_mean",
    "interest_sd",
    "boredom_hardness_mean",
    "boredom_hardness_sd",
    "forgets",
    "seconds",
)
PAIR_COLUMNS = ("a", "b", "metric", "mean_a", "mean_b", "t", "df", "p", "cohens_d", "hedges_g")


def summary_rows(result: VirtualResult) -> list[dict[str, Any]]:
    """One row per algorithm: session means over participants, with a 95% interval for engagement."""
    n = result.config.participants
    rows = []
    for name, run in result.runs.items():
        e = run.mean_engagement
        low, high = mean_interval(e.mean(), e.std(ddof=1), n)
        rows.append(
            {
                "algorithm": name,
                "engagement": float(e.mean()),
                "engagement_low": float(low),
                "engagement_high": float(high),
                "reward": float(run.mean_reward.mean()),
                "interest_mean": float(run.interest.mean()),
                "interest_sd": float(run.interest.std(ddof=1)),
                "boredom_hardness_mean": float(run.boredom_hardness.mean()),
                "boredom_hardness_sd": float(run.boredom_hardness.std(ddof=1)),
                "forgets": float(run.forgets.mean()),
                "seconds": run.seconds,
            }
        )
    return rows


def pair_rows(result: VirtualResult) -> list[dict[str, Any]]:
    return [
        {
            "a": a,
            "b": b,
            "metric": metric,
            "mean_a": t.mean_a,
            "mean_b": t.mean_b,
            "t": t.t,
            "df": t.df,
            "p": t.p,
            "cohens_d": t.cohens_d,
            "hedges_g": t.hedges_g,
        }
        for a, b, metric, t in result.comparisons()
    ]


def _csv(rows: list[dict[str, object]], columns: tuple[str, ...]) -> str:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, columns, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buffer.getvalue()


def markdown(result: VirtualResult) -> str:
    c = result.config
    lines = [
        f"## Virtual experiment: {c.participants} participants x {c.steps} steps, seed {c.seed}",
        "",
        "| algorithm | engagement [95% CI] | reward/step | interest | boredom hardness | forgets |",
        "|---|---|---|---|---|---|",
    ]
    for r in summary_rows(result):
        lines.append(
            f"| {r['algorithm']} | {r['engagement']:.3f} [{r['engagement_low']:.3f}, {r['engagement_high']:.3f}] "
            f"| {r['reward']:+.2f} | {r['interest_mean']:+.2f} ± {r['interest_sd']:.2f} "
            f"| {r['boredom_hardness_mean']:+.2f} ± {r['boredom_hardness_sd']:.2f} | {r['forgets']:.2f} |"
        )
    lines += [
        "",
        "Welch's t-test between algorithms (Hedges' g: a over b):",
        "",
        "| a | b | metric | mean a | mean b | t | p | Hedges' g |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in pair_rows(result):
        lines.append(
            f"| {r['a']} | {r['b']} | {r['metric']} | {r['mean_a']:+.3f} | {r['mean_b']:+.3f} "
            f"| {r['t']:.2f} | {format_p(r['p'])} | {r['hedges_g']:+.2f} |"
        )
    return "\n".join(lines) + "\n"


def provenance() -> dict[str, object]:
    versions = {}
    for name in ("numpy", "scipy", "matplotlib", "msgspec"):
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return {"python": sys.version.split()[0], "platform": platform.platform(), "versions": versions}


def write_report(result: VirtualResult, out: Path, argv: list[str] | None = None) -> list[Path]:
    """summary.md, summary.csv, pairs.csv, per-step.csv and results.json (config, seeds, provenance)."""
    files = {
        "summary.md": markdown(result),
        "summary.csv": _csv(summary_rows(result), SUMMARY_COLUMNS),
        "pairs.csv": _csv(pair_rows(result), PAIR_COLUMNS),
    }
    per_step = io.StringIO()
    writer = csv.writer(per_step, lineterminator="\n")
    writer.writerow(["step", *(f"{n}_{k}" for n in result.runs for k in ("mean", "low", "high"))])
    bands = {n: result.engagement_band(n) for n in result.runs}
    for step in range(result.config.steps):
        row: list[object] = [step + 1]
        for n, run in result.runs.items():
            row += [run.engagement_mean[step], bands[n][0][step], bands[n][1][step]]
        writer.writerow(row)
    files["per-step.csv"] = per_step.getvalue()
    record = {
        "config": msgspec.to_builtins(result.config),
        "seeds": {
            "master": result.config.seed,
            "population": [result.config.seed, 0],
            "person_noise": [result.config.seed, 2],
            "answers": [result.config.seed, 3],
            "algorithms": {n: [result.config.seed, 1, "crc32(name)"] for n in result.runs},
        },
        "command": argv,
        "provenance": provenance(),
        "summary": summary_rows(result),
        "population": {
            "preference_mean": float(np.mean(result.preferences)),
            **{k: [float(v.min()), float(v.max())] for k, v in result.rates.items()},
        },
    }
    files["results.json"] = json.dumps(record, indent=2) + "\n"
    paths = []
    for name, text in files.items():
        paths.append(write_private(out / name, text))
    return paths


def load_config(path: str | Path) -> VirtualConfig:
    """The config a results.json recorded (or a JSON file holding just a config), to repeat or vary a run."""
    file = Path(path)
    try:
        data = json.loads(file.read_text(encoding="utf-8"))
        return msgspec.convert(data.get("config", data) if isinstance(data, dict) else data, VirtualConfig)
    except OSError as exc:
        raise ValueError(f"{file}: cannot read it: {exc.strerror}") from None
    except (json.JSONDecodeError, msgspec.ValidationError) as exc:
        raise ValueError(f"{file}: not a virtual experiment config: {exc}") from None


# --- one study as one self-contained HTML file (manami report STUDY) -------------------------------
# The data: session.json of each participant (design), questionnaire.csv (answers), each part's step
# log (Figs. 7 and 8, degraded steps) and the session-summary.json that ``manami up`` writes (restarts,
# and the senses: which detectors and models, with their hashes) where the part ran on the robot. The template is templates/study.html (Jinja2, autoescaped); figures are PNG data URIs.


def figure_data_uri(figure: Figure) -> str:
    """A Matplotlib figure as a ``data:image/png;base64,...`` URI (the report embeds its figures)."""
    import base64

    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=90)
    return "data:image/png;base64," + base64.b64encode(buffer.getvalue()).decode("ascii")


def part_restarts(folder: Path) -> dict[str, int] | None:
    """service -> restarts during a part, from its session summary; None when the part has none."""
    from services.experiments.runners import session_restarts
    from services.up.command import SUMMARY_FILE

    return session_restarts(folder) if (folder / SUMMARY_FILE).exists() else None


def part_senses(folder: Path) -> dict[str, str] | None:
    """sensor service -> the back-end it ran during a part (detectors, models, hashes); None when not recorded."""
    from services.experiments.runners import session_senses

    return session_senses(folder) or None


def part_length(record: SessionRecord) -> str:
    """How long each part of ``record`` lasts: a simulated part its steps, one on the robot its seconds."""
    if record.runner == "simulated" and record.steps_per_part:
        return f"{record.steps_per_part} steps"
    return f"{record.duration_seconds:g} s"


def report_rows(
    folder: Path,
    record: SessionRecord,
    answers: dict[str, tuple[int, int]],
    logs: dict[str, dict[str, list[StepRecord]]],
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """A participant's row of the study report's participants table and their rows of its parts table;
    ``answers``: algorithm -> (interest, boredom hardness); ``logs``: as ``figures.load_study_logs`` gives them."""
    row = {
        "id": record.participant,
        "order": record.order,
        "runner": record.runner,
        "complete": record.complete,
        "answers": answers,
    }
    parts = []
    for part in record.parts:
        steps = logs.get(record.participant, {}).get(part.algorithm, [])
        parts.append(
            {
                "participant": record.participant,
                "part": part.part,
                "algorithm": part.algorithm,
                "seed": part.seed,
                "status": part.status,
                "steps": part.steps,
                "degraded": sum(s.degraded for s in steps),
                "missing_actuators": sum(bool(s.missing_actuators) for s in steps),
                "forgets": sum(s.forgot for s in steps),
                "restarts": part_restarts(folder / record.participant / part.folder),
                "senses": part_senses(folder / record.participant / part.folder),
                "duration": record.duration_seconds,
                "length": part_length(record),
                "detail": part.detail,
            }
        )
    return row, parts


def study_context(study: str | Path, config_path: str | None = None) -> dict[str, object]:
    """Everything the study report shows, as plain values for the template (the config's secrets redacted)."""
    from services.config import load_config, redacted
    from services.experiments.analysis import PAPER, QUESTION_NAMES, analyze, paper_results
    from services.experiments.figures import (
        figure_q_tables,
        figure_questionnaire,
        figure_talk,
        load_study_logs,
        replay_q_table,
        talk_scores,
    )
    from services.experiments.power import effects_from_results, power_ttest, power_welch
    from services.experiments.questionnaire import study_answers
    from services.experiments.study import study_sessions

    folder = Path(study)
    sessions = study_sessions(folder)
    if not sessions:
        raise ValueError(f"{folder}: no participant has a session.json yet (run `manami experiment run` first)")
    answers = study_answers(folder)
    by_participant: dict[str, dict[str, tuple[int, int]]] = {}
    for a in answers:
        by_participant.setdefault(a.participant, {})[a.algorithm] = (a.interest, a.boredom_hardness)
    logs = load_study_logs(folder)
    participants, parts = [], []
    for record in sessions:
        row, part_rows = report_rows(folder, record, by_participant.get(record.participant, {}), logs)
        participants.append(row)
        parts += part_rows
    figures = {}
    if logs:
        tables = {
            p: {a: replay_q_table(r, a, source=f"{folder}/{p}/{a}") for a, r in by.items()} for p, by in logs.items()
        }
        figures["fig7"] = figure_data_uri(figure_q_tables(tables))
        figures["fig8"] = figure_data_uri(
            figure_talk({p: {a: talk_scores(r) for a, r in by.items()} for p, by in logs.items()})
        )
    welch_rows, analysis_error = [], ""
    try:
        results = analyze(answers) if answers else []
    except ValueError as exc:
        results, analysis_error = [], str(exc)
    if not answers:
        analysis_error = "no questionnaire answers recorded yet"
    if results:
        figures["questionnaire"] = figure_data_uri(figure_questionnaire(results))
        paper = {e.question: e for e in effects_from_results(paper_results())}
        for result, effect in zip(results, effects_from_results(results)):
            t, n = result.test, min(result.test.n_a, result.test.n_b)
            welch_rows.append(
                {
                    "question": QUESTION_NAMES[result.question],
                    "frac": (t.mean_a, t.sd_a, t.n_a),
                    "q": (t.mean_b, t.sd_b, t.n_b),
                    "t": t.t,
                    "df": t.df,
                    "p": t.p,
                    "p_text": format_p(t.p),
                    "d": t.cohens_d,
                    "g": t.hedges_g,
                    "power_observed": power_ttest(t.cohens_d, n, 0.05) if math.isfinite(t.cohens_d) else math.nan,
                    "power_observed_welch": power_welch(effect, n, 0.05) if n >= 2 else math.nan,
                    "power_paper_effect": power_ttest(paper[result.question].cohens_d, n, 0.05),
                    "paper_d": paper[result.question].cohens_d,
                    "n": n,
                }
            )
    config = load_config(config_path)
    from importlib import metadata as _metadata

    try:
        version = _metadata.version("manami")
    except _metadata.PackageNotFoundError:
        version = "not installed (a source tree)"
    return {
        "study": str(folder),
        "participants": participants,
        "parts": parts,
        "figures": figures,
        "welch": welch_rows,
        "analysis_error": analysis_error,
        "version": version,
        "provenance": provenance(),
        "config": msgspec.json.format(msgspec.json.encode(redacted(config)), indent=2).decode(),
        "config_source": config_path or "the defaults (and $MANAMI_CONFIG if set)",
        "paper": PAPER,
        "restarts_file": "session-summary.json",
    }


def study_report_html(study: str | Path, config_path: str | None = None) -> str:
    from jinja2 import Environment, PackageLoader, StrictUndefined, select_autoescape

    environment = Environment(
        loader=PackageLoader("services.experiments", "templates"),
        autoescape=select_autoescape(["html"]),
        undefined=StrictUndefined,
    )
    environment.filters["num"] = lambda x, digits=2: (
        "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"
    )
    return environment.get_template("study.html").render(**study_context(study, config_path))
