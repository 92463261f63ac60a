"""Ensemble intervals, comparisons with theory and errors-in-variables fits, against scipy.stats."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from analysis.physics.statistics import (compare_to_theory, equivalence_of_means, equivalence_to_theory,
                                        errors_in_variables_fit, line_at, t_interval)


@pytest.mark.parametrize("values", [[1.0, 2.5, 1.7], [0.2, 0.3, 0.25, 0.4, 0.1, 0.33]])
def test_t_interval_matches_scipy(values):
    iv = t_interval(values)
    lo, hi = stats.t.interval(0.95, len(values) - 1, loc=np.mean(values), scale=stats.sem(values))
    assert iv.n == len(values)
    assert iv.mean == pytest.approx(np.mean(values))
    assert iv.sd == pytest.approx(np.std(values, ddof=1))
    assert iv.mean - iv.half_width == pytest.approx(lo) and iv.mean + iv.half_width == pytest.approx(hi)


def test_t_interval_of_three_runs_is_wider_than_the_normal_one():
    iv = t_interval([1.0, 2.0, 3.0])
    assert iv.half_width / iv.se == pytest.approx(stats.t.ppf(0.975, 2))  # 4.30, not 1.96


def test_one_run_gives_no_interval():
    iv = t_interval([0.7])
    assert iv.n == 1 and iv.half_width is None and iv.sd is None and "no interval" in str(iv)


def test_t_interval_names_bad_input():
    with pytest.raises(ValueError, match="finite"):
        t_interval([1.0, np.nan])
    with pytest.raises(ValueError, match="confidence"):
        t_interval([1.0, 2.0], confidence=1.5)


def test_comparison_without_theory_error_is_the_one_sample_t_test():
    values = [17.1, 15.2, 16.4, 18.0]
    c = compare_to_theory(values, 14.0)
    ref = stats.ttest_1samp(values, 14.0)
    assert c.n_sd == pytest.approx(abs(ref.statistic)) and c.p_value == pytest.approx(ref.pvalue)


def test_theory_uncertainty_adds_in_quadrature():
    values = [17.1, 15.2, 16.4, 18.0]
    se = stats.sem(values)
    c = compare_to_theory(values, 14.0, theory_sd=2 * se)
    assert c.combined_sd == pytest.approx(np.sqrt(5) * se)
    assert c.p_value > compare_to_theory(values, 14.0).p_value


def test_the_equivalence_test_is_two_one_sided_t_tests_and_its_90_percent_interval_inside_the_margin():
    values = [17.1, 15.2, 16.4, 18.0]    # mean 16.675, 2.675 above 14: its 90% interval 1.28 to 4.07
    e = equivalence_to_theory(values, 14.0, 0.0, 4.5)
    low = stats.ttest_1samp(values, 14.0 - 4.5, alternative="greater").pvalue
    high = stats.ttest_1samp(values, 14.0 + 4.5, alternative="less").pvalue
    assert e.p_value == pytest.approx(max(low, high)) and e.n == 4
    ci = stats.ttest_1samp(values, 14.0).confidence_interval(0.90)
    assert (e.low + 14.0, e.high + 14.0) == pytest.approx((ci.low, ci.high))
    assert e.within and -4.5 < e.low and e.high < 4.5
    assert not equivalence_to_theory(values, 14.0, 0.0, 4.0).within   # the interval reaches 4.07
    # the theory's own uncertainty widens the interval as in compare_to_theory, so a tight mean next to
    # an uncertain theory is not shown near it
    assert not equivalence_to_theory(values, 14.0, 1.5, 4.5).within
    with pytest.raises(ValueError, match="margin"):
        equivalence_to_theory(values, 14.0, 0.0, 0.0)


def test_the_equivalence_of_two_ensembles_is_welchs_two_one_sided_tests():
    a, b = [1.0, 2.0, 3.0, 2.5], [2.0, 2.2, 1.8, 2.1, 2.4]
    e = equivalence_of_means(a, b, 1.5)
    ci = stats.ttest_ind(a, b, equal_var=False).confidence_interval(0.90)
    assert (e.low, e.high) == pytest.approx((ci.low, ci.high)) and e.within == bool(-1.5 < ci.low and ci.high < 1.5)
    assert e.p_value < 0.05 and not equivalence_of_means(a, b, 0.5).within


def test_linear_fit_on_exact_x_is_least_squares():
    rng = np.random.default_rng(4)
    x = np.linspace(0, 10, 12)
    y = 1.5 + 0.8 * x + rng.normal(0, 0.5, x.size)
    fit = errors_in_variables_fit(x, y)
    ref = stats.linregress(x, y)
    assert fit.slope == pytest.approx(ref.slope) and fit.slope_se == pytest.approx(ref.stderr)
    assert fit.intercept == pytest.approx(ref.intercept)
    assert fit.half_width == pytest.approx(stats.t.ppf(0.975, x.size - 2) * ref.stderr)


def test_noisy_regressor_is_not_flattened():
    rng = np.random.default_rng(11)
    truth = np.linspace(1, 10, 400)
    sx, sy = 1.5, 0.3
    x = truth + rng.normal(0, sx, truth.size)
    y = 2.0 * truth + rng.normal(0, sy, truth.size)
    ols = stats.linregress(x, y).slope
    fit = errors_in_variables_fit(x, y, sx=sx, sy=sy)
    assert ols < 2.0 - 5 * stats.linregress(x, y).stderr  # least squares on x is biased low
    assert abs(fit.slope - 2.0) < fit.half_width


def test_power_law_exponent_and_prefactor():
    rng = np.random.default_rng(2)
    x = np.geomspace(0.01, 1, 10)
    y = 3.0 * x**1.5 * np.exp(rng.normal(0, 0.02, x.size))
    fit = errors_in_variables_fit(x, y, sx=0.001 * x, sy=0.02 * y, kind="power")
    assert fit.kind == "power" and fit.n == 10
    assert abs(fit.slope - 1.5) < fit.half_width < 0.1
    assert fit.intercept == pytest.approx(3.0, rel=0.1)


def test_fit_names_bad_input():
    with pytest.raises(ValueError, match="x > 0"):
        errors_in_variables_fit([-1, 1, 2], [1, 2, 3], kind="power")
    with pytest.raises(ValueError, match="at least 3"):
        errors_in_variables_fit([1, 2], [1, 2])
    with pytest.raises(ValueError, match="sy"):
        errors_in_variables_fit([1, 2, 3], [1, 2, 4], sx=0.1)


def test_a_line_read_between_its_points_covers_the_true_line_at_its_confidence():
    rng = np.random.default_rng(7)
    x = np.repeat([np.log(5.0), np.log(10.0)], 7)   # two strokes, 7 runs each, as the sweep's
    x_at, true_at, sigma = np.log(8.7), 2.0 + 3.0 * np.log(8.7), 0.4
    hits, sds = 0, []
    for _ in range(2000):
        iv = line_at(x, 2.0 + 3.0 * x + rng.normal(0, sigma, x.size), x_at)
        hits += abs(iv.mean - true_at) <= iv.half_width
        sds.append(iv.sd)
    assert iv.n == 14
    assert hits / 2000 == pytest.approx(0.95, abs=0.015)
    assert np.mean(np.square(sds)) == pytest.approx(sigma ** 2, rel=0.05)   # s^2 is unbiased


def test_a_line_read_at_the_mean_of_its_x_has_the_half_width_of_the_mean():
    x, y = np.array([0.0, 0.0, 1.0, 1.0, 2.0]), np.array([0.1, -0.1, 1.2, 0.8, 2.0])
    iv = line_at(x, y, float(x.mean()))
    fit = stats.linregress(x, y)
    s = np.sqrt(np.sum((y - fit.intercept - fit.slope * x) ** 2) / 3)
    assert iv.mean == pytest.approx(fit.intercept + fit.slope * x.mean())
    assert iv.half_width == pytest.approx(stats.t.ppf(0.975, 3) * s / np.sqrt(5))


@pytest.mark.parametrize("x, y, match", [([1.0, 1.0, 1.0], [1.0, 2.0, 3.0], "at 2 or more x"),
                                         ([1.0, 2.0], [1.0, 2.0], "at least 3 points"),
                                         ([1.0, 2.0, 3.0], [1.0, 2.0], "pair up")])
def test_a_line_that_cannot_carry_an_interval_is_refused(x, y, match):
    with pytest.raises(ValueError, match=match):
        line_at(x, y, 1.5)
