"""analysis.physics.transient on synthetic ensembles with a known answer."""
import math

import numpy as np
import pandas as pd
import pytest

from analysis.physics.transient import (cycles_to_band, ensemble, ensemble_stats, fit_exponential,
                                peak_force_per_cycle, slope_per_cycle, steady_state)


def exponential_ensemble(steady=20.0, amplitude=10.0, tau=4.0, sigma=0.3, cycles=61, runs=4,
                         seed=1):
    """runs x cycles of steady + amplitude exp(-n / tau) + Gaussian noise of SD sigma."""
    rng = np.random.default_rng(seed)
    n = np.arange(cycles)
    clean = steady + amplitude * np.exp(-n / tau)
    return ensemble({f"run{r}": pd.Series(clean + rng.normal(0, sigma, cycles), index=n)
                     for r in range(runs)})


def test_exponential_with_a_fixed_tolerance_reaches_the_band_at_tau_log_amplitude_over_band():
    table = exponential_ensemble(sigma=0.005)
    s = steady_state(table, tolerance=0.1, smooth=1, n_boot=0)
    expected = math.ceil(4.0 * math.log(10.0 / 0.1))  # first n with 10 exp(-n/4) <= 0.1: 19
    assert s.reached
    assert s.n_steady == expected
    assert s.value == pytest.approx(20.0, abs=0.01)


def test_smoothing_moves_the_cycle_count_by_at_most_one():
    table = exponential_ensemble(sigma=0.005)
    s = steady_state(table, tolerance=0.1, smooth=3, n_boot=0)
    assert abs(s.n_steady - 19) <= 1


def test_band_in_run_to_run_sds_follows_the_noise_level():
    table = exponential_ensemble(sigma=0.3)
    s = steady_state(table, band_sd=1.0, smooth=3, n_boot=200)
    assert s.sd_run == pytest.approx(0.3, rel=0.3)
    assert s.band == pytest.approx(s.sd_run)
    expected = 4.0 * math.log(10.0 / s.band)
    assert s.reached
    assert abs(s.n_steady - expected) <= 2
    lo, hi = s.n_steady_range
    assert lo <= s.n_steady <= hi
    # the steady value is unbiased within its standard error (a few of them)
    assert abs(s.value - 20.0) < 4 * s.value_err + 0.05
    assert s.window == (40, 60)


def test_a_start_closer_to_the_steady_value_needs_fewer_cycles():
    far = steady_state(exponential_ensemble(amplitude=10.0), band_sd=1.0, n_boot=0)
    near = steady_state(exponential_ensemble(amplitude=1.0), band_sd=1.0, n_boot=0)
    assert near.n_steady < far.n_steady
    assert far.n_steady - near.n_steady == pytest.approx(4.0 * math.log(10.0), abs=2)


def test_exponential_fit_recovers_the_time_constant():
    table = exponential_ensemble(sigma=0.3)
    stats = ensemble_stats(table)
    fit = fit_exponential(stats["mean"], stats["sem"])
    assert fit["tau"] == pytest.approx(4.0, rel=0.15)
    assert abs(fit["tau"] - 4.0) < 3 * fit["tau_err"] + 0.1
    assert fit["steady"] == pytest.approx(20.0, abs=0.1)
    assert fit["amplitude"] == pytest.approx(10.0, rel=0.1)


def test_a_series_still_drifting_is_not_steady():
    table = exponential_ensemble(tau=200.0, amplitude=10.0, sigma=0.05, cycles=31)
    s = steady_state(table, band_sd=1.0, n_boot=100)
    assert not s.reached
    assert math.isnan(s.n_steady)
    assert s.drift < -s.band  # falling: the mean over the window still moves by more than the band
    assert s.p_not_reached > 0.9
    assert s.n_steady_range[1] == math.inf


def test_a_series_steady_from_the_start_needs_no_cycles():
    table = exponential_ensemble(amplitude=0.0, sigma=0.3, cycles=30)
    s = steady_state(table, band_sd=1.0, n_boot=200)
    assert s.reached
    assert s.n_steady == 0
    assert s.n_steady_range == (0.0, 0.0)
    assert math.isnan(fit_exponential(table.mean(axis=1))["tau"])


def test_cycles_to_band_is_nan_when_the_last_cycle_is_outside():
    mean = pd.Series([5.0, 1.0, 0.0, 0.0, 3.0], index=[1, 2, 3, 4, 5])
    assert math.isnan(cycles_to_band(mean, 0.0, 1.0))
    assert cycles_to_band(mean.iloc[:4], 0.0, 1.0) == 2


def test_steady_state_rejects_one_run_nan_and_short_windows():
    table = exponential_ensemble(cycles=30)
    with pytest.raises(ValueError, match="at least 2 runs"):
        steady_state(table[["run0"]])
    bad = table.copy()
    bad.iloc[3, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        steady_state(bad)
    with pytest.raises(ValueError, match="at least 3"):
        steady_state(table.iloc[:6], steady_fraction=1 / 3)


def test_ensemble_keeps_only_cycles_present_in_every_run():
    a = pd.Series([1.0, 2.0, 3.0], index=[0, 1, 2])
    b = pd.Series([1.0, 2.0], index=[0, 1])
    table = ensemble({"a": a, "b": b})
    assert list(table.index) == [0, 1]
    assert list(table.columns) == ["a", "b"]


def test_slope_per_cycle_takes_the_pulled_back_frames_indexed_by_cycles_done():
    surface = pd.DataFrame({"frame": range(5), "cycle": [0, 0, 1, 1, 2],
                            "phase_rad": [0, np.pi, 0, np.pi, 0],
                            "beta_deg": [0.0, 1.0, 5.0, 6.0, 8.0]})
    beta = slope_per_cycle(surface)
    assert list(beta.index) == [0, 1, 2]
    assert list(beta) == [0.0, 5.0, 8.0]
    assert list(slope_per_cycle(surface, np.pi)) == [1.0, 6.0]


def test_peak_force_per_cycle_counts_cycles_from_one_and_drops_incomplete_ones():
    force = pd.DataFrame({"cycle": [0, 1, 2], "P_max_N": [0.1, 0.2, 0.3],
                          "complete": [True, True, False]})
    peak = peak_force_per_cycle(force)
    assert list(peak.index) == [1, 2]
    assert list(peak) == [0.1, 0.2]
    assert len(peak_force_per_cycle(force, complete_only=False)) == 3
