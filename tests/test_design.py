"""The campaign's power calculations against cases with known answers."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from analysis.errors import InvalidParameter
from analysis.physics.design import exponent_power, pooled_sd, runs_for_difference, runs_for_exponent


def test_a_one_sample_test_of_one_sd_needs_ten_runs_and_two_ensembles_seventeen_each():
    # the textbook values for alpha = 0.05 two-sided, power 0.8, effect size 1 (d = delta / sd)
    assert runs_for_difference(2.0, 2.0) == 10
    assert runs_for_difference(2.0, 2.0, two_sample=True) == 17
    assert runs_for_difference(1.0, 10.0) == 3      # 2 runs (1 dof) reach only 0.73 even at 10 SDs
    assert runs_for_difference(1.0, 100.0) == 2     # never fewer than two: no interval from one run
    from statsmodels.stats.power import TTestIndPower, TTestPower
    for sd, delta, two in ((2.0, 1.0, False), (1.0, 0.3, True), (0.4, 0.1, True)):
        n = runs_for_difference(sd, delta, two_sample=two)
        solver = TTestIndPower() if two else TTestPower()
        assert solver.power(delta / sd, n, 0.05) >= 0.8 > solver.power(delta / sd, n - 1, 0.05)
    assert runs_for_difference(1.0, 0.5) > runs_for_difference(1.0, 1.0)


def test_the_exponent_power_matches_a_simulated_fit():
    rng = np.random.default_rng(7)
    x = np.array([0.005, 0.01, 0.015, 0.02])
    sd_log, n, delta = 0.4, 3, 1.0
    p = exponent_power(sd_log, x, n, delta)
    xs = np.log(np.repeat(x, n))
    rejected = 0
    trials = 4000
    for _ in range(trials):   # the truth is b = 1 + delta; test b = 1
        y = (1 + delta) * xs + rng.normal(0, sd_log, xs.size)
        fit = stats.linregress(xs, y)
        t = (fit.slope - 1) / fit.stderr
        rejected += abs(t) > stats.t.ppf(0.975, xs.size - 2)
    assert rejected / trials == pytest.approx(p, abs=0.03)


def test_more_scatter_needs_more_runs_and_a_wider_range_fewer():
    x = [0.005, 0.01, 0.015, 0.02]
    assert runs_for_exponent(0.8, x, 1.0) > runs_for_exponent(0.4, x, 1.0)
    assert runs_for_exponent(0.4, [0.005, 0.04], 1.0) < runs_for_exponent(0.4, [0.005, 0.01], 1.0)
    n = runs_for_exponent(0.4, x, 1.0)
    assert exponent_power(0.4, x, n, 1.0) >= 0.8 > exponent_power(0.4, x, n - 1, 1.0)


def test_pooled_sd_weights_ensembles_by_their_degrees_of_freedom():
    sd, dof = pooled_sd([[1.0, 3.0], [10.0, 10.0, 13.0], [5.0], [np.nan, 2.0, 4.0]])
    ss = 2.0 + 6.0 + 2.0
    assert dof == 1 + 2 + 1 and sd == pytest.approx(np.sqrt(ss / 4))


def test_bad_spreads_are_refused_by_name():
    with pytest.raises(InvalidParameter, match="sd = 0"):
        runs_for_difference(0, 1)
    with pytest.raises(InvalidParameter, match="two distinct values"):
        exponent_power(0.3, [0.01, 0.01], 3, 1.0)


def test_runs_against_a_theory_without_uncertainty_are_the_one_sample_t_tests():
    from analysis.physics.design import runs_against_theory

    assert runs_against_theory(2.0, 0.0, 2.0) == runs_for_difference(2.0, 2.0) == 10
    assert runs_for_difference(1.0, 10.0, two_sample=True) == 2   # the root below 2: two runs, not an error


def test_a_theorys_own_uncertainty_costs_runs_and_beyond_a_point_no_number_of_runs_resolves():
    from analysis.physics.design import runs_against_theory

    assert runs_against_theory(2.0, 0.5, 2.0) > runs_against_theory(2.0, 0.0, 2.0)
    # 2.8 theory SDs (1.96 + 0.84) is the most a perfectly known mean can be from the theory and
    # still be found at 80% power: a difference of 2 deg at a theory SD of 0.8 never is
    assert runs_against_theory(2.0, 0.8, 2.0) is None
    assert runs_against_theory(0.84, 0.82, 2.0) is None and runs_against_theory(0.84, 0.4, 2.0) == 6


def test_the_runs_against_a_theory_reach_the_power_they_promise_in_a_simulation():
    from analysis.physics.design import runs_against_theory

    rng = np.random.default_rng(11)
    sd, theory_sd, delta = 1.0, 0.3, 1.5
    n = runs_against_theory(sd, theory_sd, delta)

    def power(k, trials=3000):
        # the truth is delta above the theory's central value; the theory itself is off by its SD
        hits = 0
        for _ in range(trials):
            x = rng.normal(delta, sd, k)
            se = x.std(ddof=1) / np.sqrt(k)
            theory = rng.normal(0.0, theory_sd)
            t = abs(x.mean() - theory) / np.hypot(se, theory_sd)
            hits += t > stats.t.ppf(0.975, k - 1)
        return hits / trials
    assert power(n) >= 0.75 and power(n - 1) < power(n)


def test_large_effects_need_the_fewest_runs_where_scipys_noncentral_t_gives_nan():
    from analysis.physics.design import _two_sided_power

    # scipy's nct.cdf of the far tail is NaN from a noncentrality of about 10: a power of NaN read
    # as "not reached" asked 5 runs for an effect of 9.6 SD and 2 for 10
    effects = np.linspace(1.0, 40.0, 79)
    runs = [runs_for_difference(1.0, e, two_sample=True) for e in effects]
    assert runs == sorted(runs, reverse=True) and runs[-1] == 2
    assert runs_for_difference(1.4, 13.5, two_sample=True) == 2
    powers = [_two_sided_power(nc, dof, 0.05) for nc in (10.0, 20.0, 60.0) for dof in (2, 6, 26)]
    assert all(np.isfinite(powers)) and all(0.99 < p <= 1.0 for p in powers)


def test_the_runs_to_show_a_mean_within_a_margin_reach_the_power_they_promise_in_a_simulation():
    from analysis.physics.design import runs_for_equivalence, theory_sd_for_equivalence
    from analysis.physics.statistics import equivalence_to_theory

    rng = np.random.default_rng(5)
    sd, theory_sd, difference, margin = 1.0, 0.2, 0.3, 1.0
    n = runs_for_equivalence(sd, theory_sd, difference, margin)

    def power(k, trials=2000):
        hits = 0
        for _ in range(trials):
            theory = rng.normal(0.0, theory_sd)   # the theory itself off by its SD
            hits += equivalence_to_theory(rng.normal(difference, sd, k), theory, theory_sd, margin).within
        return hits / trials
    assert power(n) >= 0.78 and power(max(n // 2, 2)) < 0.7
    # no runs show a difference at the margin; a theory too uncertain must shrink first, to the SD
    # at which infinitely many runs just reach the power
    assert runs_for_equivalence(sd, 0.0, 1.0, 1.0) is None
    need = theory_sd_for_equivalence(difference, margin)
    assert runs_for_equivalence(sd, need * 1.05, difference, margin) is None
    assert runs_for_equivalence(sd, need * 0.9, difference, margin) is not None

