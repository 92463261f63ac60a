"""Free surface and failure plane: tilted synthetic piles and prescribed failure planes."""

import numpy as np
import pytest

from analysis.physics.surface import failure_angles, surface_profiles, surface_slope

R = 0.001                    # m, grain radius
X_EDGES = np.arange(-0.01, 0.2 + 1e-9, 2 * R)


def tilted_pile(rng, wall_x, h0, beta_deg, n_grains=8000, length=0.15):
    """Grains of radius R filling wall_x < x < wall_x + length below the surface
    h0 + (x - wall_x) tan(beta) (their tops touch at most that surface)."""
    x = rng.uniform(wall_x + R, wall_x + length, n_grains)
    top = h0 + (x - wall_x) * np.tan(np.radians(beta_deg))
    z = R + (top - 2 * R) * np.sqrt(rng.uniform(size=n_grains))   # denser toward the top
    return np.column_stack([x, rng.uniform(0, 0.005, n_grains), z])


def test_surface_profile_is_the_highest_grain_top_per_bin():
    positions = np.array([[0.0005, 0, 0.003], [0.0015, 0, 0.004], [0.0025, 0, 0.002],
                          [0.0045, 0, 0.001]])
    radius = np.array([0.0005, 0.001, 0.0005, 0.0005])
    h = surface_profiles(positions, radius, np.array([0, 0.002, 0.004, 0.006]), median_bins=1)
    np.testing.assert_allclose(h, [0.005, 0.0025, 0.0015])
    h = surface_profiles(positions, radius, np.array([0, 0.002, 0.004, 0.006, 0.008]))
    assert np.isnan(h[3])


def test_slope_of_tilted_surfaces_within_half_a_degree():
    rng = np.random.default_rng(0)
    cases = [(0.0, 0.05, 12.0), (0.01, 0.04, -5.0), (-0.005, 0.06, 25.0)]   # wall_x, h0, beta
    positions = np.stack([tilted_pile(rng, *case) for case in cases])
    h = surface_profiles(positions, np.full(positions.shape[1], R), X_EDGES)
    centres = 0.5 * (X_EDGES[1:] + X_EDGES[:-1])
    wall_x = np.array([c[0] for c in cases])
    table = surface_slope(centres, h, wall_x, window_m=(0.005, 0.08))
    np.testing.assert_allclose(table["beta_deg"], [c[2] for c in cases], atol=0.5)
    np.testing.assert_allclose(table["h0_m"], [c[1] for c in cases], atol=2 * R)
    assert (table["beta_err_deg"] < 0.5).all()
    np.testing.assert_array_equal(table["cycle"], [0, 0, 1])
    np.testing.assert_allclose(table["phase_rad"], [0, np.pi, 0])


def test_a_grain_bouncing_above_the_surface_does_not_change_the_profile():
    rng = np.random.default_rng(1)
    pile = tilted_pile(rng, 0.0, 0.05, 10.0)
    flyer = np.array([[0.0301, 0.002, 0.09]])
    positions = np.concatenate([pile, flyer])
    radius = np.full(len(positions), R)
    bin_of_flyer = np.searchsorted(X_EDGES, flyer[0, 0]) - 1
    raw = surface_profiles(positions, radius, X_EDGES, median_bins=1)
    robust = surface_profiles(positions, radius, X_EDGES)
    assert raw[bin_of_flyer] == pytest.approx(0.09 + R)
    surface_there = 0.05 + 0.03 * np.tan(np.radians(10.0))
    assert robust[bin_of_flyer] == pytest.approx(surface_there, abs=2 * R)


def test_slope_needs_three_bins_in_the_window():
    centres = np.array([0.001, 0.003, 0.005])
    h = np.array([[0.05, 0.051, np.nan]])
    table = surface_slope(centres, h, np.array([0.0]), window_m=(0.0, 0.01))
    assert np.isnan(table.loc[0, "beta_deg"]) and table.loc[0, "n_bins"] == 2


def failure_run(rng, alpha_push_deg, alpha_pull_deg, n_cycles=3, n_grains=6000, stroke=0.004,
                outliers=0.01, noise=0.02):
    """Positions (2 n_cycles + 1, grains, 3) and wall positions: in each half cycle the grains
    above the plane through the foot of the wall (middle of its stroke) at the given angle slide
    along it by the stroke, up on the push and down on the pull; the others stay, apart from
    noise (a fraction of the stroke) and a fraction of outliers that move anyway."""
    wall = np.where(np.arange(2 * n_cycles + 1) % 2, stroke, 0.0)
    positions = np.empty((2 * n_cycles + 1, n_grains, 3))
    positions[0] = np.column_stack([rng.uniform(stroke, 0.15, n_grains),
                                    rng.uniform(0, 0.005, n_grains),
                                    rng.uniform(0, 0.06, n_grains)])
    foot = stroke / 2
    for f in range(2 * n_cycles):
        alpha = np.radians(alpha_push_deg if f % 2 == 0 else alpha_pull_deg)
        sign = 1 if f % 2 == 0 else -1
        p = positions[f]
        above = p[:, 2] > (p[:, 0] - foot) * np.tan(alpha)
        above |= rng.uniform(size=n_grains) < outliers
        step = rng.normal(0, noise * stroke, (n_grains, 3))
        step[above, 0] += sign * stroke * np.cos(alpha)
        step[above, 2] += sign * stroke * np.sin(alpha)
        positions[f + 1] = p + step
    return positions, wall


def test_failure_angle_of_prescribed_planes_within_half_a_degree():
    positions, wall = failure_run(np.random.default_rng(2), alpha_push_deg=32.0,
                                  alpha_pull_deg=58.0)
    table = failure_angles(positions, wall, frames_per_cycle=2)
    assert list(table["half"]) == ["push", "pull"] * 3
    np.testing.assert_array_equal(table["cycle"], [0, 0, 1, 1, 2, 2])
    expected = np.where(table["half"] == "push", 32.0, 58.0)
    np.testing.assert_allclose(table["alpha_deg"], expected, atol=0.5)
    assert (table["misclassified_fraction"] < 0.02).all()
    assert (table["moving_fraction"] > 0.05).all()


def test_no_failure_plane_when_nothing_moves():
    positions, wall = failure_run(np.random.default_rng(3), 30.0, 60.0, outliers=0.0)
    positions[:] = positions[0]
    table = failure_angles(positions, wall)
    assert table["alpha_deg"].isna().all()


def test_shear_band_angle_recovers_the_plane_a_rigid_wedge_slides_on():
    from analysis.physics.surface import shear_band_angles

    D = 0.005
    gx, gz = np.meshgrid(np.arange(0.5, 60) * D / 2, np.arange(0.5, 24) * D / 2, indexing="ij")
    x, z = gx.ravel(), gz.ravel()
    for alpha in (25.0, 40.0):
        t = np.radians(alpha)
        wedge = z > x * np.tan(t)
        step = 0.004 * np.stack([np.cos(t) * wedge, np.sin(t) * wedge], axis=1)
        frames = np.zeros((3, x.size, 3))
        frames[:, :, 0], frames[:, :, 2] = x, z
        frames[1, :, 0] += step[:, 0]
        frames[1, :, 2] += step[:, 1]
        wall = np.array([0.0, 0.004 * np.cos(t), 0.0])
        table = shear_band_angles(frames, wall, frames_per_cycle=2, bin_m=D, reach_m=0.05)
        push = table[table["half"] == "push"]["alpha_strain_deg"].iloc[0]
        assert push == pytest.approx(alpha, abs=3.0)
