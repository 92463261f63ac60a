"""Wall force per cycle from a synthetic force series with known extremes."""

import numpy as np
import pandas as pd
import pytest

from analysis.physics.wallforce import STANDARD_GRAVITY_M_S2, force_per_cycle, force_unit_N

RHO, H0, THICKNESS = 1500.0, 0.05, 0.005       # kg/m^3, m, m
SAMPLES = 64                                   # per cycle, one of them at phase pi


def force_series(n_cycles, samples_last=SAMPLES):
    """P = a_c - b_c cos(phase): minimum a_c - b_c at phase 0 (pulled back), maximum a_c + b_c
    at phase pi (pushed), with a_c, b_c growing cycle by cycle."""
    cycle = np.repeat(np.arange(n_cycles), SAMPLES)
    phase = np.tile(2 * np.pi * np.arange(SAMPLES) / SAMPLES, n_cycles)
    keep = (cycle < n_cycles - 1) | (np.arange(len(cycle)) % SAMPLES < samples_last)
    cycle, phase = cycle[keep], phase[keep]
    a, b = 1.0 + 0.5 * cycle, 0.8 + 0.1 * cycle
    return pd.DataFrame({
        "step": np.arange(len(cycle)) * 100,
        "time_s": (cycle + phase / (2 * np.pi)) * 0.5,
        "wall_x_m": 0.002 * (1 - np.cos(phase)),
        "P_N": a - b * np.cos(phase),
        "cycle": cycle,
        "phase": phase,
    })


def test_force_unit_is_rho_g_h0_squared_over_two_times_thickness():
    assert force_unit_N(RHO, H0, THICKNESS) == pytest.approx(
        RHO * STANDARD_GRAVITY_M_S2 * H0**2 / 2 * THICKNESS)


def test_extremes_max_and_min_per_cycle():
    table = force_per_cycle(force_series(4), RHO, H0, THICKNESS)
    c = np.arange(4)
    a, b = 1.0 + 0.5 * c, 0.8 + 0.1 * c
    assert list(table.index) == [0, 1, 2, 3]
    np.testing.assert_allclose(table["P_pulled_N"], a - b)
    np.testing.assert_allclose(table["P_pushed_N"], a + b)
    np.testing.assert_allclose(table["P_max_N"], a + b)
    np.testing.assert_allclose(table["P_min_N"], a - b)
    unit = force_unit_N(RHO, H0, THICKNESS)
    np.testing.assert_allclose(table["P_max_rel"], (a + b) / unit)
    np.testing.assert_allclose(table["P_pulled_rel"], (a - b) / unit)
    assert table["complete"].all() and (table["n_samples"] == SAMPLES).all()


def test_maximum_away_from_the_extremes_is_found():
    force = force_series(2)
    spike = (force.cycle == 1) & np.isclose(force.phase, np.pi / 2)
    force.loc[spike, "P_N"] = 10.0
    table = force_per_cycle(force, RHO, H0, THICKNESS)
    assert table.loc[1, "P_max_N"] == 10.0
    assert table.loc[1, "P_pushed_N"] == pytest.approx(1.5 + 0.9)
    assert table.loc[0, "P_max_N"] == pytest.approx(1.8)


def test_height_per_cycle_scales_each_cycle():
    h0 = pd.Series([0.05, 0.06, 0.07], index=[0, 1, 2])
    table = force_per_cycle(force_series(3), RHO, h0, THICKNESS)
    expected = table["P_min_N"] / force_unit_N(RHO, h0.to_numpy(), THICKNESS)
    np.testing.assert_allclose(table["P_min_rel"], expected)


def test_a_cut_last_cycle_is_not_complete():
    table = force_per_cycle(force_series(3, samples_last=20), RHO, H0, THICKNESS)
    np.testing.assert_array_equal(table["complete"], [True, True, False])
    assert table.loc[2, "n_samples"] == 20
    assert table.loc[2, "P_pulled_N"] == pytest.approx(2.0 - 1.0)   # a - b of cycle 2
    assert np.isnan(table.loc[2, "P_pushed_N"])        # the cut cycle never reached phase pi
