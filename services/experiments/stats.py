"""The statistics of the paper and of virtual experiments: Welch's t-test (SciPy), effect sizes, intervals.

Standard deviations are sample standard deviations (ddof = 1), as the paper's "mean +- SD" are.
"""

from __future__ import annotations

import math
import warnings

import msgspec
import numpy as np
from scipy import stats


class Welch(msgspec.Struct, frozen=True):
    """Welch's t-test of group a against group b, with the groups' summaries and the effect sizes."""

    mean_a: float
    sd_a: float
    n_a: int
    mean_b: float
    sd_b: float
    n_b: int
    t: float
    df: float
    p: float
    cohens_d: float
    hedges_g: float


def welch_df(sd_a: float, n_a: int, sd_b: float, n_b: int) -> float:
    """Welch-Satterthwaite degrees of freedom (SciPy's summary-statistics test does not return them)."""
    va, vb = sd_a**2 / n_a, sd_b**2 / n_b
    denominator = va**2 / (n_a - 1) + vb**2 / (n_b - 1)
    return (va + vb) ** 2 / denominator if denominator > 0 else math.nan


def cohens_d(mean_a: float, sd_a: float, n_a: int, mean_b: float, sd_b: float, n_b: int) -> float:
    """(mean_a - mean_b) over the pooled standard deviation."""
    pooled = math.sqrt(((n_a - 1) * sd_a**2 + (n_b - 1) * sd_b**2) / (n_a + n_b - 2))
    if pooled == 0:
        return 0.0 if mean_a == mean_b else math.copysign(math.inf, mean_a - mean_b)
    return (mean_a - mean_b) / pooled


def hedges_g(d: float, n_a: int, n_b: int) -> float:
    """Cohen's d with the small-sample correction J = 1 - 3 / (4 (n_a + n_b) - 9)."""
    return d * (1 - 3 / (4 * (n_a + n_b) - 9))


def welch_from_stats(mean_a: float, sd_a: float, n_a: int, mean_b: float, sd_b: float, n_b: int) -> Welch:
    """Welch's test from means, SDs and sizes (``scipy.stats.ttest_ind_from_stats``, equal_var=False)."""
    for name, n in (("n_a", n_a), ("n_b", n_b)):
        if n < 2:
            raise ValueError(f"{name} = {n}: Welch's test needs at least 2 answers per group")
    with warnings.catch_warnings(), np.errstate(divide="ignore", invalid="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)  # both SDs 0: t and p are undefined (nan)
        result = stats.ttest_ind_from_stats(mean_a, sd_a, n_a, mean_b, sd_b, n_b, equal_var=False)
    d = cohens_d(mean_a, sd_a, n_a, mean_b, sd_b, n_b)
    return Welch(
        mean_a=float(mean_a),
        sd_a=float(sd_a),
        n_a=int(n_a),
        mean_b=float(mean_b),
        sd_b=float(sd_b),
        n_b=int(n_b),
        t=float(result.statistic),
        df=welch_df(sd_a, n_a, sd_b, n_b),
        p=float(result.pvalue),
        cohens_d=d,
        hedges_g=hedges_g(d, n_a, n_b),
    )


def welch(a: np.ndarray | list[float], b: np.ndarray | list[float]) -> Welch:
    """Welch's test of two samples (``scipy.stats.ttest_ind``, equal_var=False)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    for name, x in (("a", a), ("b", b)):
        if x.size < 2:
            raise ValueError(f"group {name} has {x.size} values: Welch's test needs at least 2")
    with warnings.catch_warnings(), np.errstate(divide="ignore", invalid="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        result = stats.ttest_ind(a, b, equal_var=False)
    sd_a, sd_b = float(a.std(ddof=1)), float(b.std(ddof=1))
    d = cohens_d(float(a.mean()), sd_a, a.size, float(b.mean()), sd_b, b.size)
    return Welch(
        mean_a=float(a.mean()),
        sd_a=sd_a,
        n_a=int(a.size),
        mean_b=float(b.mean()),
        sd_b=sd_b,
        n_b=int(b.size),
        t=float(result.statistic),
        df=float(result.df),
        p=float(result.pvalue),
        cohens_d=d,
        hedges_g=hedges_g(d, a.size, b.size),
    )


def mean_interval(mean: np.ndarray, sd: np.ndarray, n: int, level: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
    """The t-interval of a mean: (low, high) arrays."""
    half = stats.t.ppf(0.5 + level / 2, n - 1) * np.asarray(sd) / math.sqrt(n)
    return np.asarray(mean) - half, np.asarray(mean) + half


def format_p(p: float) -> str:
    """p as a paper prints it: ``p < 0.001``, ``p < 0.01`` or ``p = 0.09``."""
    if math.isnan(p):
        return "p = nan"
    if p < 0.001:
        return "p < 0.001"
    if p < 0.01:
        return "p < 0.01"
    return f"p = {p:.2f}"
