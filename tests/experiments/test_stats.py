"""Welch's test and effect sizes: the paper's p-values from its summary statistics, and hand-computed cases."""

import math

import numpy as np
import pytest

from services.experiments.analysis import paper_results
from services.experiments.stats import cohens_d, format_p, hedges_g, mean_interval, welch, welch_df, welch_from_stats


def test_the_papers_interest_p_is_0_09():
    result = welch_from_stats(2.17, 0.41, 6, 0.67, 1.75, 6)
    assert round(result.p, 2) == 0.09
    assert result.p == pytest.approx(0.0908, abs=5e-5)
    # by hand: se = sqrt(0.41^2/6 + 1.75^2/6) = 0.73378; t = 1.5 / se
    assert result.t == pytest.approx(1.5 / math.sqrt(0.41**2 / 6 + 1.75**2 / 6))
    assert result.df == pytest.approx(5.55, abs=0.01)
    assert format_p(result.p) == "p = 0.09"


def test_the_papers_boredom_hardness_p_is_below_0_01():
    result = welch_from_stats(1.17, 1.72, 6, -1.8, 0.98, 6)
    assert result.p < 0.01
    assert result.p == pytest.approx(0.00635, abs=5e-5)
    assert result.t == pytest.approx(2.97 / math.sqrt(1.72**2 / 6 + 0.98**2 / 6))
    assert format_p(result.p) == "p < 0.01"


def test_paper_results_are_both_questions_in_order():
    results = paper_results()
    assert [r.question for r in results] == ["interest", "boredom_hardness"]
    assert [round(r.test.p, 3) for r in results] == [0.091, 0.006]


def test_welch_on_samples_by_hand():
    a, b = [1, 2, 3, 4], [2, 5, 6, 9]
    result = welch(a, b)
    # means 2.5 and 5.5; variances 5/3 and 25/3; se^2 = (5/3 + 25/3) / 4 = 2.5
    assert result.t == pytest.approx(-3 / math.sqrt(2.5))
    assert result.df == pytest.approx(2.5**2 / ((5 / 12) ** 2 / 3 + (25 / 12) ** 2 / 3))
    assert result.df == pytest.approx(welch_df(math.sqrt(5 / 3), 4, math.sqrt(25 / 3), 4))
    assert (result.mean_a, result.mean_b, result.n_a) == (2.5, 5.5, 4)
    assert result.sd_a == pytest.approx(math.sqrt(5 / 3))
    # the same test from the summaries
    again = welch_from_stats(2.5, math.sqrt(5 / 3), 4, 5.5, math.sqrt(25 / 3), 4)
    assert again.p == pytest.approx(result.p)


def test_effect_sizes_by_hand():
    # pooled SD = sqrt((5 * 4 + 5 * 1) / 10) = sqrt(2.5)
    d = cohens_d(3.0, 2.0, 6, 1.0, 1.0, 6)
    assert d == pytest.approx(2 / math.sqrt(2.5))
    assert hedges_g(d, 6, 6) == pytest.approx(d * (1 - 3 / 39))
    assert cohens_d(1.0, 0.0, 5, 1.0, 0.0, 5) == 0.0
    assert cohens_d(2.0, 0.0, 5, 1.0, 0.0, 5) == math.inf


def test_identical_constant_groups_give_nan_not_a_warning():
    result = welch([1, 1, 1], [1, 1, 1])
    assert math.isnan(result.p) and result.cohens_d == 0.0
    assert format_p(result.p) == "p = nan"


def test_too_few_values_are_refused():
    with pytest.raises(ValueError, match="group a has 1 values"):
        welch([1], [1, 2])
    with pytest.raises(ValueError, match="n_b = 1"):
        welch_from_stats(1, 1, 3, 1, 1, 1)


def test_mean_interval_is_the_t_interval():
    low, high = mean_interval(np.array([1.0]), np.array([2.0]), 16)
    assert high[0] - 1.0 == pytest.approx(2.1314 * 2.0 / 4, abs=1e-4)  # t(0.975, 15) = 2.1314
    assert 1.0 - low[0] == pytest.approx(high[0] - 1.0)


@pytest.mark.parametrize(
    ("p", "text"), [(0.0004, "p < 0.001"), (0.004, "p < 0.01"), (0.0908, "p = 0.09"), (0.5, "p = 0.50")]
)
def test_format_p(p, text):
    assert format_p(p) == text
