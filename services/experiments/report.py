"""A virtual experiment's results as tables (Markdown, CSV) and a JSON record that repeats the run."""

from __future__ import annotations

import csv
import io
import json
import platform
import sys
from importlib import metadata
from pathlib import Path

import msgspec
import numpy as np

from services.experiments.stats import format_p, mean_interval
from services.experiments.virtual import VirtualResult

SUMMARY_COLUMNS = ("algorithm", "engagement", "engagement_low", "engagement_high", "reward", "interest_mean",
                   "interest_sd", "boredom_hardness_mean", "boredom_hardness_sd", "forgets", "seconds")
PAIR_COLUMNS = ("a", "b", "metric", "mean_a", "mean_b", "t", "df", "p", "cohens_d", "hedges_g")


def summary_rows(result: VirtualResult) -> list[dict[str, object]]:
    """One row per algorithm: session means over participants, with a 95% interval for engagement."""
    n = result.config.participants
    rows = []
    for name, run in result.runs.items():
        e = run.mean_engagement
        low, high = mean_interval(e.mean(), e.std(ddof=1), n)
        rows.append({
            "algorithm": name, "engagement": float(e.mean()), "engagement_low": float(low),
            "engagement_high": float(high), "reward": float(run.mean_reward.mean()),
            "interest_mean": float(run.interest.mean()), "interest_sd": float(run.interest.std(ddof=1)),
            "boredom_hardness_mean": float(run.boredom_hardness.mean()),
            "boredom_hardness_sd": float(run.boredom_hardness.std(ddof=1)),
            "forgets": float(run.forgets.mean()), "seconds": run.seconds,
        })
    return rows


def pair_rows(result: VirtualResult) -> list[dict[str, object]]:
    return [
        {"a": a, "b": b, "metric": metric, "mean_a": t.mean_a, "mean_b": t.mean_b, "t": t.t, "df": t.df, "p": t.p,
         "cohens_d": t.cohens_d, "hedges_g": t.hedges_g}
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
    lines += ["", "Welch's t-test between algorithms (Hedges' g: a over b):", "",
              "| a | b | metric | mean a | mean b | t | p | Hedges' g |", "|---|---|---|---|---|---|---|---|"]
    for r in pair_rows(result):
        lines.append(f"| {r['a']} | {r['b']} | {r['metric']} | {r['mean_a']:+.3f} | {r['mean_b']:+.3f} "
                     f"| {r['t']:.2f} | {format_p(r['p'])} | {r['hedges_g']:+.2f} |")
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
    out.mkdir(parents=True, exist_ok=True)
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
        "seeds": {"master": result.config.seed, "population": [result.config.seed, 0],
                  "person_noise": [result.config.seed, 2], "answers": [result.config.seed, 3],
                  "algorithms": {n: [result.config.seed, 1, "crc32(name)"] for n in result.runs}},
        "command": argv,
        "provenance": provenance(),
        "summary": summary_rows(result),
        "population": {"preference_mean": float(np.mean(result.preferences)),
                       **{k: [float(v.min()), float(v.max())] for k, v in result.rates.items()}},
    }
    files["results.json"] = json.dumps(record, indent=2) + "\n"
    paths = []
    for name, text in files.items():
        (out / name).write_text(text, encoding="utf-8")
        paths.append(out / name)
    return paths


def load_config(path: str | Path):
    """The config a results.json recorded (or a JSON file holding just a config), to repeat or vary a run."""
    from services.experiments.virtual import VirtualConfig

    file = Path(path)
    try:
        data = json.loads(file.read_text(encoding="utf-8"))
        return msgspec.convert(data.get("config", data) if isinstance(data, dict) else data, VirtualConfig)
    except OSError as exc:
        raise ValueError(f"{file}: cannot read it: {exc.strerror}") from None
    except (json.JSONDecodeError, msgspec.ValidationError) as exc:
        raise ValueError(f"{file}: not a virtual experiment config: {exc}") from None
