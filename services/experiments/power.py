"""How many participants a study needs: the power of Welch's test, by formula and by simulation.

- By formula, two ways side by side, both from a library, no approximation of our own:
  ``statsmodels``' ``TTestIndPower`` on Cohen's d (the usual planning figure: two groups of equal
  SD), and Welch's test itself with the two groups' own SDs, from SciPy's noncentral t: under the
  alternative, Welch's t is (approximately, Welch's own approximation) noncentral t with the
  Welch-Satterthwaite df and noncentrality (mean a - mean b) / sqrt(sd_a^2 / n + sd_b^2 / n).
- By simulation (``simulated_power``): the share of virtual studies of N + N simulated people in
  which Welch's test finds the effect (p < alpha), for a range of N.

Effects come from the paper (``paper_effects``: interest d 1.18, boredom hardness d 2.12), from a
completed study's answers, or from a virtual study.
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import msgspec
import numpy as np
from scipy import stats

from services.common.private_files import open_private

from services.experiments.analysis import PAPER, PAPER_N, QUESTION_NAMES, QuestionResult
from services.experiments.stats import welch, welch_df

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from services.experiments.virtual import VirtualConfig

#: the largest group size searched for a Welch power (beyond it a study is not a plan)
MAX_N = 100_000


class Effect(msgspec.Struct, frozen=True):
    """One question's effect: FRAC (a) against Q-learning (b), and how many per group it was seen with."""

    question: str
    mean_a: float
    sd_a: float
    mean_b: float
    sd_b: float
    n: int  # per group, in the data the effect comes from
    cohens_d: float

    @property
    def name(self) -> str:
        return QUESTION_NAMES.get(self.question, self.question)


class PlanRow(msgspec.Struct, frozen=True):
    effect: str
    cohens_d: float
    n_per_group: int  # TTestIndPower, rounded up
    n_per_group_welch: int  # Welch with the two SDs, the smallest n reaching the power
    power_at_source_n: float  # the power the source's own n had (TTestIndPower)
    power_at_source_n_welch: float
    source_n: int


def effects_from_results(results: Sequence[QuestionResult]) -> list[Effect]:
    return [
        Effect(
            question=r.question,
            mean_a=r.test.mean_a,
            sd_a=r.test.sd_a,
            mean_b=r.test.mean_b,
            sd_b=r.test.sd_b,
            n=min(r.test.n_a, r.test.n_b),
            cohens_d=r.test.cohens_d,
        )
        for r in results
    ]


def paper_effects() -> list[Effect]:
    """The paper's effects, from its means and SDs (n = 6 per group): d 1.18 and 2.12."""
    from services.experiments.analysis import paper_results

    results = paper_results()
    assert [r.question for r in results] == list(PAPER)
    return effects_from_results(results)


def power_ttest(d: float, n: int, alpha: float) -> float:
    """Two-sided power of the two-sample t-test for Cohen's d with n per group (statsmodels)."""
    from statsmodels.stats.power import TTestIndPower

    power = float(TTestIndPower().power(effect_size=abs(d), nobs1=n, alpha=alpha, ratio=1.0, alternative="two-sided"))
    if math.isnan(power):  # SciPy's noncentral t fails far in the tail away from the effect (d sqrt(n/2) ~ 10
        # and more), which is then below 1e-30: the tail on the effect's side is the power
        power = float(TTestIndPower().power(effect_size=abs(d), nobs1=n, alpha=alpha / 2, alternative="larger"))
    return power


def n_for_power_ttest(d: float, power: float, alpha: float) -> int:
    """Participants per group for ``power`` (statsmodels' solve_power, rounded up)."""
    from statsmodels.stats.power import TTestIndPower

    _check(power, alpha)
    if d == 0:
        raise ValueError("an effect of d = 0 cannot be found with any number of participants")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # solve_power's root finder warns on its way to the answer
        n = TTestIndPower().solve_power(
            effect_size=abs(d), alpha=alpha, power=power, ratio=1.0, alternative="two-sided"
        )
    return max(2, math.ceil(float(np.asarray(n).item()) - 1e-9))


def power_welch(effect: Effect, n: int, alpha: float) -> float:
    """Two-sided power of Welch's test with the effect's own two SDs and n per group (SciPy's nct)."""
    if n < 2:
        raise ValueError(f"n = {n}: Welch's test needs 2 or more per group")
    se = math.sqrt(effect.sd_a**2 / n + effect.sd_b**2 / n)
    if se == 0:
        return 1.0 if effect.mean_a != effect.mean_b else alpha
    df = welch_df(effect.sd_a, n, effect.sd_b, n)
    noncentrality = (effect.mean_a - effect.mean_b) / se
    critical = stats.t.ppf(1 - alpha / 2, df)
    # P(T < -c) as P(T' > c) with T' = -T: SciPy's nct.cdf gives nan far in the lower tail (a large
    # noncentrality: n = 1000), its sf does not
    return float(stats.nct.sf(critical, df, noncentrality) + stats.nct.sf(critical, df, -noncentrality))


def n_for_power_welch(effect: Effect, power: float, alpha: float) -> int:
    """The smallest n per group whose Welch power reaches ``power`` (power rises with n: bisection)."""
    _check(power, alpha)
    if effect.mean_a == effect.mean_b:
        raise ValueError(f"{effect.name}: equal means cannot be told apart with any number of participants")
    low, high = 2, 2
    while power_welch(effect, high, alpha) < power:
        low, high = high, high * 2
        if high > MAX_N:
            raise ValueError(f"{effect.name}: more than {MAX_N} per group would be needed")
    while low < high:
        middle = (low + high) // 2
        if power_welch(effect, middle, alpha) >= power:
            high = middle
        else:
            low = middle + 1
    return high


def plan(effects: Sequence[Effect], power: float = 0.8, alpha: float = 0.05) -> list[PlanRow]:
    """One row per effect: participants per group for ``power``, and the power the source's n had."""
    _check(power, alpha)
    return [
        PlanRow(
            effect=e.name,
            cohens_d=e.cohens_d,
            n_per_group=n_for_power_ttest(e.cohens_d, power, alpha),
            n_per_group_welch=n_for_power_welch(e, power, alpha),
            power_at_source_n=power_ttest(e.cohens_d, e.n, alpha),
            power_at_source_n_welch=power_welch(e, e.n, alpha),
            source_n=e.n,
        )
        for e in effects
    ]


def _check(power: float, alpha: float) -> None:
    if not 0 < alpha < 1:
        raise ValueError(f"alpha = {alpha} must lie between 0 and 1")
    if not alpha < power < 1:
        raise ValueError(f"power = {power} must lie between alpha ({alpha}) and 1")


def markdown_plan(rows: Sequence[PlanRow], power: float, alpha: float, source: str) -> str:
    lines = [
        f"## Participants per group for power {power:g} at alpha {alpha:g} (two-sided), effects from {source}",
        "",
        "| effect | Cohen's d | n per group (t-test on d) | n per group (Welch, both SDs) "
        "| power with the source's n + n (t-test on d) | (Welch) |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r.effect} | {r.cohens_d:.2f} | {r.n_per_group} | {r.n_per_group_welch} "
            f"| {r.power_at_source_n:.2f} (n = {r.source_n}) | {r.power_at_source_n_welch:.2f} |"
        )
    lines += [
        "",
        "t-test on d: statsmodels TTestIndPower. Welch: SciPy's noncentral t with the Welch-Satterthwaite"
        " df and the two groups' own SDs.",
    ]
    return "\n".join(lines) + "\n"


# --- by simulation ---------------------------------------------------------------------------------


class SimulatedPower(msgspec.Struct, frozen=True):
    """For each N, the share of ``studies`` virtual studies of N + N in which Welch's p < alpha."""

    sizes: tuple[int, ...]
    studies: int
    alpha: float
    power: dict[str, tuple[float, ...]]  # question -> one share per size


def simulated_power(
    answers: Callable[[int], dict[str, tuple[np.ndarray, np.ndarray]]],
    sizes: Sequence[int],
    studies: int,
    alpha: float = 0.05,
) -> SimulatedPower:
    """``answers(k)`` gives k simulated people's answers per question, (FRAC, Q-learning) arrays of
    length k, independent people; each size N uses ``studies`` disjoint groups of N of them."""
    if studies < 1 or not sizes or min(sizes) < 2:
        raise ValueError(f"need studies >= 1 and sizes of 2 or more (got {studies} studies, sizes {list(sizes)})")
    found: dict[str, list[float]] = {}
    for n in sizes:
        drawn = answers(n * studies)
        for question, (a, b) in drawn.items():
            hits = 0
            for study in range(studies):
                part = slice(study * n, (study + 1) * n)
                test = welch(a[part], b[part])
                hits += bool(test.p < alpha) and test.mean_a > test.mean_b
            found.setdefault(question, []).append(hits / studies)
    return SimulatedPower(
        sizes=tuple(sizes), studies=studies, alpha=alpha, power={q: tuple(v) for q, v in found.items()}
    )


def virtual_answers(config: VirtualConfig) -> Callable[[int], dict[str, tuple[np.ndarray, np.ndarray]]]:
    """``answers`` for ``simulated_power`` from the virtual engine: k people of ``config``'s person
    meet FRAC-Q-learning and Q-learning; each call draws new people (its own seed)."""
    from services.experiments.virtual import QUESTIONS, run_virtual

    calls = iter(range(1, 1 << 30))

    def answers(k: int) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        run = run_virtual(
            msgspec.structs.replace(
                config, participants=k, algorithms=("frac", "q"), seed=config.seed * 1000 + next(calls)
            )
        )
        return {q: (run.runs["frac"].answers(q), run.runs["q"].answers(q)) for q in QUESTIONS}

    return answers


def figure_power(
    result: SimulatedPower,
    rows: Sequence[PlanRow] = (),
    path: str | os.PathLike[str] | None = None,
    dpi: int = 90,
) -> Figure:
    """The simulated power curve per question, with the paper's 6 + 6 and the target power marked."""
    from matplotlib.figure import Figure

    figure = Figure(figsize=(6.5, 3.4), layout="constrained")
    ax = figure.subplots()
    for question, shares in result.power.items():
        ax.plot(result.sizes, shares, marker="o", label=f"{QUESTION_NAMES.get(question, question)} (simulated)")
    for index, row in enumerate(rows):
        ax.axvline(
            row.n_per_group_welch,
            linestyle=":",
            linewidth=1,
            color="grey",
            label="n for power 0.8 by formula (Welch)" if index == 0 else None,
        )
    ax.axvline(PAPER_N, color="black", linewidth=0.8, linestyle="--", label=f"the paper's {PAPER_N} + {PAPER_N}")
    ax.axhline(0.8, color="grey", linewidth=0.8)
    ax.set_ylim(0, 1.02)
    ax.set_xlabel("participants per group (N + N)")
    ax.set_ylabel(f"share of studies with p < {result.alpha:g}")
    ax.set_title(f"Power by simulation: {result.studies} virtual studies per N", fontsize=9)
    ax.legend(fontsize=7)
    if path is not None:
        with open_private(path, "wb") as handle:
            figure.savefig(handle, dpi=dpi, format=os.fspath(path).rsplit(".", 1)[-1])
    return figure
