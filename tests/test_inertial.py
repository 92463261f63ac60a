"""The inertial number measured in the shear band: a prescribed simple-shear band of known strain
and depth gives back the I computed by hand."""
from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.physics.inertial import band_inertial_numbers, band_summary

CELL = 2e-3                  # m, the grid of the strain field
NX, NZ = 30, 15              # cells; grains at the cells' mid-height, two per cell
BAND_ROW = 5                 # the row the band's shear is centred on
STRAIN = 0.05                # shear strain of the band per half cycle
PERIOD = 1.0                 # s
RADIUS = 1e-3                # m
RHO_GRAIN, RHO_BULK = 1100.0, 900.0
G = 9.80665                  # m/s^2, standard gravity


def banded_run(cycles=1):
    """Frames at both extremes: over each push the grains above the band's lower row slide in x
    by STRAIN times their height above it, up to two cells (a linear profile across three rows,
    so only the middle one has the full strain on the grid); each pull brings them back."""
    ix, iz = np.meshgrid(np.arange(NX), np.arange(NZ), indexing="ij")
    # x as the grid's edges are computed (from the leftmost grain on), so none falls on the wrong side
    x = np.concatenate([0.25 * CELL + ix.ravel() * CELL, 0.75 * CELL + ix.ravel() * CELL])
    z = np.concatenate([(iz.ravel() + 0.5) * CELL] * 2)
    rest = np.column_stack([x, np.zeros_like(x), z])
    z_low = (BAND_ROW - 0.5) * CELL
    pushed = rest.copy()
    pushed[:, 0] += STRAIN * np.clip(z - z_low, 0.0, 2 * CELL)
    frames = np.stack([rest, pushed] * cycles + [rest])
    time = np.arange(len(frames)) * PERIOD / 2
    wall = np.tile([0.0, 0.002], cycles + 1)[:len(frames)]
    surface_x = np.arange(NX) * CELL + CELL / 2
    surface_h = np.full((len(frames), NX), NZ * CELL)
    return frames, time, wall, surface_x, surface_h


def measure(overload_Pa=0.0, cycles=1):
    frames, time, wall, sx, sh = banded_run(cycles)
    return band_inertial_numbers(frames, np.full(frames.shape[1], RADIUS), wall, time, 2,
                                 grain_density_kg_m3=RHO_GRAIN, bulk_density_kg_m3=RHO_BULK,
                                 surface_x_m=sx, surface_h_m=sh, overload_Pa=overload_Pa,
                                 bin_m=CELL, reach_m=1.0)


def test_a_simple_shear_band_gives_the_inertial_number_computed_by_hand():
    table = measure()
    depth = NZ * CELL - (BAND_ROW + 0.5) * CELL          # 19 mm below the surface
    rate = STRAIN / (PERIOD / 2)                          # 0.1 per second
    expected = rate * 2 * RADIUS / math.sqrt(RHO_BULK * G * depth / RHO_GRAIN)   # 5.12e-4
    assert set(table["half"]) == {"push", "pull"}
    np.testing.assert_allclose(table["z_m"], (BAND_ROW + 0.5) * CELL)   # the band's row only
    np.testing.assert_allclose(table["strain"], STRAIN, rtol=1e-9)
    np.testing.assert_allclose(table["pressure_Pa"], RHO_BULK * G * depth, rtol=1e-9)
    np.testing.assert_allclose(table["inertial_number"], expected, rtol=1e-9)
    assert expected == pytest.approx(5.12e-4, rel=1e-3)


def test_a_lid_adds_its_load_to_the_pressure_of_the_band():
    depth = NZ * CELL - (BAND_ROW + 0.5) * CELL
    expected = (STRAIN / (PERIOD / 2)) * 2 * RADIUS / math.sqrt((RHO_BULK * G * depth + 100.0) / RHO_GRAIN)
    np.testing.assert_allclose(measure(overload_Pa=100.0)["inertial_number"], expected, rtol=1e-9)


def test_band_summary_pools_the_half_cycles_of_the_steady_window():
    table = measure(cycles=4)
    later = table["cycle"] >= 2
    table.loc[later, "inertial_number"] *= 10   # the later cycles ten times faster
    summary = band_summary(table, first_cycle=2)
    assert summary["inertial_number_band_samples"] == later.sum() == 2 * 2 * 2 * NX
    assert summary["inertial_number_band_median"] == pytest.approx(table.loc[later, "inertial_number"].median())
    assert summary["inertial_number_band_p90"] >= summary["inertial_number_band_median"]
    assert band_summary(None)["inertial_number_band_median"] is None


@pytest.mark.liggghts
def test_a_real_runs_band_inertial_number_is_recorded_and_near_the_estimate(contact_run):
    import json

    from analysis import read_analysis
    from liggghts_driver.runfolder import MANIFEST, hdf5_path

    manifest = json.loads((contact_run / MANIFEST).read_text())
    m = manifest["metrics"]   # the analysis as the run's manifest records it
    median, p90 = m["inertial_number_band_median"], m["inertial_number_band_p90"]
    estimate = manifest["derived"]["inertial_number"]
    assert m["inertial_number_estimate"] == estimate
    assert np.isfinite(median) and 0 < median <= p90
    assert estimate / 10 < median < 10 * estimate
    band = read_analysis(hdf5_path(contact_run))["band_inertial"]
    assert set(band["half"]) == {"push", "pull"} and (band["pressure_Pa"] > 0).all()
    assert m["inertial_number_band_samples"] == np.isfinite(band["inertial_number"]).sum()
