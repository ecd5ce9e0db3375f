"""manami plan: the power of Welch's test, checked against other computations and published tables."""

from __future__ import annotations

import math
import os
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest
from scipy import stats

from services.experiments.power import (
    Effect,
    n_for_power_ttest,
    n_for_power_welch,
    paper_effects,
    plan,
    power_ttest,
    power_welch,
    simulated_power,
)
from services.testing import ROOT


def hand_power(d: float, n: int, alpha: float) -> float:
    """The two-sample t-test's power from its definition: noncentral t, df 2n - 2, ncp d sqrt(n/2)."""
    df, ncp = 2 * n - 2, d * math.sqrt(n / 2)
    critical = stats.t.ppf(1 - alpha / 2, df)
    return stats.nct.sf(critical, df, ncp) + stats.nct.cdf(-critical, df, ncp)


def test_the_papers_effects_are_the_reported_d() -> None:
    effects = paper_effects()
    assert [e.name for e in effects] == ["interest", "boredom hardness"]
    assert [round(e.cohens_d, 2) for e in effects] == [1.18, 2.12]
    assert all(e.n == 6 for e in effects)


@pytest.mark.parametrize(("d", "n"), [(0.5, 64), (1.18, 6), (2.12, 6), (0.8, 10)])
def test_statsmodels_power_is_the_noncentral_t_by_hand(d: float, n: int) -> None:
    assert power_ttest(d, n, 0.05) == pytest.approx(hand_power(d, n, 0.05), abs=1e-9)


@pytest.mark.parametrize(
    ("mean_a", "sd_a", "mean_b", "sd_b"), [(0.654, 0.841, -0.051, 0.883), (2.36, 0.579, 1.328, 0.760)]
)
@pytest.mark.parametrize("n", [1000, 5000])
def test_the_power_of_a_large_virtual_study_is_a_number_not_nan(
    mean_a: float, sd_a: float, mean_b: float, sd_b: float, n: int
) -> None:
    """`manami virtual`'s 1000 participants: SciPy's noncentral t cdf is nan that far in the tail; the power
    is then 1 to double precision (the normal approximation's miss is below 1e-70)."""
    d = (mean_a - mean_b) / math.sqrt((sd_a**2 + sd_b**2) / 2)
    effect = Effect(question="interest", mean_a=mean_a, sd_a=sd_a, mean_b=mean_b, sd_b=sd_b, n=n, cohens_d=d)
    for power in (power_welch(effect, n, 0.05), power_ttest(d, n, 0.05)):
        assert power == pytest.approx(1.0, abs=1e-12)
    (row,) = plan([effect])
    assert row.power_at_source_n == row.power_at_source_n_welch == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize(("d", "n"), [(0.2, 394), (0.5, 64), (0.8, 26)])
def test_participants_match_cohens_table_for_power_080(d: float, n: int) -> None:
    # Cohen (1988), Table 2.4.1, two-sided alpha 0.05: small, medium and large effects
    assert n_for_power_ttest(d, 0.8, 0.05) == n


def test_welch_with_equal_sds_is_the_t_test_and_its_n_is_the_smallest_reaching_the_power() -> None:
    equal = Effect(question="interest", mean_a=1.0, sd_a=1.0, mean_b=0.0, sd_b=1.0, n=6, cohens_d=1.0)
    for n in (3, 6, 17):
        assert power_welch(equal, n, 0.05) == pytest.approx(power_ttest(1.0, n, 0.05), abs=1e-9)
    interest = paper_effects()[0]
    n = n_for_power_welch(interest, 0.8, 0.05)
    assert power_welch(interest, n, 0.05) >= 0.8 > power_welch(interest, n - 1, 0.05)


def test_welch_power_agrees_with_simulated_normal_samples() -> None:
    # the paper's interest: 2.17 +- 0.41 against 0.67 +- 1.75, 6 a group
    interest = paper_effects()[0]
    rng = np.random.default_rng(5)
    a = rng.normal(interest.mean_a, interest.sd_a, (40_000, 6))
    b = rng.normal(interest.mean_b, interest.sd_b, (40_000, 6))
    share = float(np.mean(stats.ttest_ind(a, b, axis=1, equal_var=False).pvalue < 0.05))
    assert power_welch(interest, 6, 0.05) == pytest.approx(share, abs=0.015)


def test_one_row_per_effect_with_the_power_of_the_papers_six_and_six() -> None:
    rows = plan(paper_effects(), power=0.8, alpha=0.05)
    interest, hardness = rows
    assert (interest.effect, hardness.effect) == ("interest", "boredom hardness")
    assert (interest.n_per_group, hardness.n_per_group) == (13, 5)
    assert interest.power_at_source_n == pytest.approx(hand_power(interest.cohens_d, 6, 0.05), abs=1e-9)
    assert 0.45 < interest.power_at_source_n < 0.46 and 0.91 < hardness.power_at_source_n < 0.92
    assert interest.n_per_group_welch == 14  # the unequal SDs cost a participant a group


@pytest.mark.parametrize(
    ("power", "alpha", "named"), [(0.8, 0.0, "alpha = 0.0"), (1.0, 0.05, "power = 1.0"), (0.01, 0.05, "power = 0.01")]
)
def test_a_power_or_alpha_out_of_range_is_refused(power: float, alpha: float, named: str) -> None:
    with pytest.raises(ValueError, match=named):
        plan(paper_effects(), power=power, alpha=alpha)


def test_simulated_power_of_normal_answers_matches_the_formula() -> None:
    effect = Effect(question="q", mean_a=1.0, sd_a=1.0, mean_b=0.0, sd_b=1.5, n=6, cohens_d=0.78)
    rng = np.random.default_rng(0)

    def answers(k: int) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        return {"q": (rng.normal(1.0, 1.0, k), rng.normal(0.0, 1.5, k))}

    result = simulated_power(answers, [5, 20], studies=2000)
    for n, share in zip(result.sizes, result.power["q"]):
        # one-sided hits only (FRAC higher); the other tail is below 0.001 here
        assert share == pytest.approx(power_welch(effect, n, 0.05), abs=0.03)


@pytest.mark.process
def test_manami_plan_paper_prints_and_writes_the_rows(tmp_path) -> None:
    out = subprocess.run(
        [sys.executable, "-m", "services.cli", "plan", "--paper", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    text = (tmp_path / "plan.md").read_text()
    assert "| interest | 1.18 | 13 | 14 | 0.46 (n = 6) | 0.40 |" in text
    assert "| boredom hardness | 2.12 | 5 | 5 | 0.91 (n = 6) | 0.89 |" in text
    assert text in out.stdout


def manami(*args: str) -> subprocess.CompletedProcess[str]:
    result = subprocess.run(
        [sys.executable, "-m", "services.cli", *args], capture_output=True, text=True, cwd=ROOT, timeout=300
    )
    assert result.returncode == 0, result.stderr
    return result


@pytest.mark.process
def test_manami_plan_from_a_virtual_study_and_by_simulation_draws_the_power_curve(tmp_path) -> None:
    from services.experiments.stats import cohens_d

    virtual = tmp_path / "virtual"
    manami(
        "virtual",
        "--participants",
        "40",
        "--steps",
        "20",
        "--algorithms",
        "frac,q",
        "--no-plots",
        "--quiet",
        "--out",
        str(virtual),
    )
    import json

    summary = {r["algorithm"]: r for r in json.loads((virtual / "results.json").read_text())["summary"]}
    d = cohens_d(
        summary["frac"]["interest_mean"],
        summary["frac"]["interest_sd"],
        40,
        summary["q"]["interest_mean"],
        summary["q"]["interest_sd"],
        40,
    )
    out = tmp_path / "plan"
    manami(
        "plan",
        "--virtual",
        str(virtual / "results.json"),
        "--simulate",
        "--sizes",
        "3,6,12",
        "--studies",
        "15",
        "--steps",
        "20",
        "--person",
        "default",
        "--out",
        str(out),
    )
    text = (out / "plan.md").read_text()
    assert f"| interest | {d:.2f} |" in text
    rows = [line for line in text.splitlines() if line.startswith(("| 3 |", "| 6 |", "| 12 |"))]
    assert len(rows) == 3 and all(0 <= float(c) <= 1 for r in rows for c in r.strip("|").split("|")[1:])
    from matplotlib.image import imread

    image = imread(out / "plan-power.png")
    assert image.shape[0] > 100 and image.std() > 0  # drawn, not blank


@pytest.mark.process
def test_a_study_without_answers_is_refused_naming_the_folder(tmp_path) -> None:
    result = subprocess.run(
        [sys.executable, "-m", "services.cli", "plan", "--study", str(tmp_path)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert result.returncode == 2 and str(tmp_path) in result.stderr


@pytest.mark.process
def test_manami_plan_from_a_completed_study_uses_its_answers(tmp_path) -> None:
    from services.experiments.analysis import analyze
    from services.experiments.questionnaire import study_answers

    for participant in ("P01", "P02", "P03"):
        manami(
            "experiment", "run", participant, "--simulated", "--steps", "10", "--pause", "0", "--study", str(tmp_path)
        )
    results = analyze(study_answers(tmp_path))
    manami("plan", "--study", str(tmp_path), "--power", "0.9", "--alpha", "0.01", "--out", str(tmp_path / "plan"))
    text = (tmp_path / "plan" / "plan.md").read_text()
    assert "power 0.9 at alpha 0.01" in text
    for result in results:
        d = result.test.cohens_d
        row = next(line for line in text.splitlines() if line.startswith(f"| {result.question.replace('_', ' ')} |"))
        assert f"| {d:.2f} |" in row and f"{power_ttest(d, 3, 0.01):.2f} (n = 3)" in row


@pytest.mark.process
def test_each_source_plans_into_its_own_folder_so_one_plan_does_not_replace_another(tmp_path) -> None:
    def plan_in(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [sys.executable, "-m", "services.cli", "plan", *args],
            capture_output=True,
            text=True,
            cwd=tmp_path,
            timeout=120,
            env={**os.environ, "PYTHONPATH": str(ROOT)},
        )

    paper = plan_in("--paper")
    assert paper.returncode == 0, paper.stderr
    (tmp_path / "runs" / "v7").mkdir(parents=True)
    (tmp_path / "runs" / "v7" / "results.json").write_text(
        '{"config": {"participants": 10}, "summary": ['
        '{"algorithm": "frac", "interest_mean": 1, "interest_sd": 1, "boredom_hardness_mean": 1, "boredom_hardness_sd": 1},'
        '{"algorithm": "q", "interest_mean": 0, "interest_sd": 1, "boredom_hardness_mean": 0, "boredom_hardness_sd": 1}]}'
    )
    virtual = plan_in("--virtual", "runs/v7/results.json")
    assert virtual.returncode == 0, virtual.stderr
    assert "from the paper" in (tmp_path / "data" / "plan" / "paper" / "plan.md").read_text()
    assert "runs/v7/results.json" in (tmp_path / "data" / "plan" / "virtual-v7" / "plan.md").read_text()
    assert virtual.stdout.splitlines()[-1] == f"wrote {Path('data/plan/virtual-v7/plan.md')}"
