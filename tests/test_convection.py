"""Convection: a prescribed steady roll plus Gaussian steps must come back from the analysis."""

import numpy as np
import pytest

from analysis.physics.convection import (
    MeanField,
    cycle_displacements,
    divergence,
    divergence_ratio,
    grid_edges,
    half_cycle_displacements,
    mean_field,
    mean_speed,
    nearest_grains,
    stream_function,
    tracks,
)
from tests.synthetic_roll import A, H, L, psi_roll, roll_velocity

SIGMA = 4.0e-4               # m per cycle, per-component step noise
BIN = 0.005                  # m


def roll_trajectories(n_grains, n_cycles, sigma, seed=0):
    """Stroboscopic positions (cycles + 1, grains, 3): one roll step plus noise per cycle."""
    rng = np.random.default_rng(seed)
    pos = np.empty((n_cycles + 1, n_grains, 3))
    pos[0] = rng.uniform([0, 0, 0], [L, 0.005, H], size=(n_grains, 3))
    for n in range(n_cycles):
        u, w = roll_velocity(pos[n, :, 0], pos[n, :, 2])
        noise = rng.normal(0.0, sigma, size=(n_grains, 2))
        pos[n + 1] = pos[n]
        pos[n + 1, :, 0] += u + noise[:, 0]
        pos[n + 1, :, 2] += w + noise[:, 1]
    return pos


def cell_average_of_roll(x_edges, z_edges):
    """Exact mean of (u, w) over each rectangular cell, from psi at the cell edges."""
    def integral_sin(edges, length):
        return length / np.pi * (np.cos(np.pi * edges[:-1] / length)
                                 - np.cos(np.pi * edges[1:] / length))

    sx, sz = np.sin(np.pi * x_edges / L), np.sin(np.pi * z_edges / H)
    ix, iz = integral_sin(x_edges, L), integral_sin(z_edges, H)
    area = np.diff(x_edges)[:, None] * np.diff(z_edges)[None, :]
    u = A * ix[:, None] * np.diff(sz)[None, :] / area
    w = -A * np.diff(sx)[:, None] * iz[None, :] / area
    return u, w


def roll_mean_field(sigma):
    strobe = roll_trajectories(4000, 200, sigma)
    start, step = cycle_displacements(strobe, frames_per_cycle=1)
    edges = np.arange(0, L + BIN / 2, BIN), np.arange(0, H + BIN / 2, BIN)
    return mean_field(start, step, *edges)


@pytest.fixture(scope="module")
def roll_field():
    return roll_mean_field(SIGMA)


def test_cycle_displacements_compare_frames_of_the_same_phase():
    rng = np.random.default_rng(1)
    strobe = np.cumsum(rng.normal(size=(6, 10, 3)), axis=0)
    push = rng.normal(size=(5, 10, 3))
    positions = np.empty((11, 10, 3))
    positions[0::2] = strobe
    positions[1::2] = strobe[:-1] + push

    start, step = cycle_displacements(positions, frames_per_cycle=2)
    np.testing.assert_array_equal(start, strobe[:-1])
    np.testing.assert_allclose(step, np.diff(strobe, axis=0))

    start_push, d_push = half_cycle_displacements(positions, 2, "push")
    start_pull, d_pull = half_cycle_displacements(positions, 2, "pull")
    np.testing.assert_allclose(d_push, push)
    np.testing.assert_array_equal(start_pull, strobe[:-1] + push)
    np.testing.assert_allclose(d_push + d_pull, step)


def test_half_cycles_need_a_frame_at_phase_pi():
    with pytest.raises(ValueError, match="phase pi"):
        half_cycle_displacements(np.zeros((9, 2, 3)), frames_per_cycle=3)


def test_mean_field_recovers_the_roll_within_its_standard_error(roll_field):
    f = roll_field
    u_true, w_true = cell_average_of_roll(f.x_edges, f.z_edges)
    z_u = (f.u - u_true) / f.stderr_u
    z_w = (f.w - w_true) / f.stderr_w
    z_all = np.concatenate([z_u.ravel(), z_w.ravel()])
    assert np.isfinite(z_all).all()
    assert 0.8 < np.mean(z_all**2) < 1.25          # chi^2 per degree of freedom
    assert np.mean(np.abs(z_all) < 3) > 0.98
    # the standard error is that of the noise, and the field is well above it
    np.testing.assert_allclose(f.stderr_u * np.sqrt(f.count), SIGMA, rtol=0.1)
    assert np.nanmax(np.abs(f.u)) > 30 * np.nanmax(f.stderr_u)


@pytest.mark.parametrize("sigma, tolerance", [(0.0, 0.015), (SIGMA, 0.05)])
def test_stream_function_matches_the_prescribed_roll(sigma, tolerance):
    f = roll_mean_field(sigma)
    xc, zc = np.meshgrid(f.x, f.z, indexing="ij")
    expected = psi_roll(xc, zc) - psi_roll(f.x[0], f.z[0])
    psi = stream_function(f)
    assert np.max(np.abs(psi - expected)) < tolerance * A
    # positive: up along the far side, back along the top, down along the wall
    assert psi[len(f.x) // 2, len(f.z) // 2] > 0.9 * A


def test_divergence_is_near_zero_for_the_roll_and_not_for_a_compression(roll_field):
    f = roll_field
    assert divergence_ratio(f) < 0.15
    # interior cells: the divergence is what the noise of the four neighbours makes of zero
    div = divergence(f)[1:-1, 1:-1]
    var = ((f.stderr_u[2:, 1:-1] ** 2 + f.stderr_u[:-2, 1:-1] ** 2) / (2 * BIN) ** 2
           + (f.stderr_w[1:-1, 2:] ** 2 + f.stderr_w[1:-1, :-2] ** 2) / (2 * BIN) ** 2)
    assert 0.7 < np.mean(div**2 / var) < 1.4

    rng = np.random.default_rng(2)
    start = rng.uniform([0, 0, 0], [L, 0, H], size=(20000, 3))
    step = 0.01 * start                                  # isotropic compression, div = 0.02
    field = mean_field(start, step, *grid_edges(start, BIN))
    assert divergence_ratio(field) == pytest.approx(np.sqrt(2), rel=0.05)
    assert np.nanmedian(divergence(field)) == pytest.approx(0.02, rel=0.05)


def test_gaussian_kernel_keeps_a_linear_flow_and_shrinks_the_error_as_expected():
    rng = np.random.default_rng(3)
    start = rng.uniform([0, 0, 0], [L, 0, H], size=(400000, 3))
    shear = 0.01                                         # u = shear * z, m per cycle
    step = np.zeros_like(start)
    step[:, 0] = shear * start[:, 2] + rng.normal(0, SIGMA, len(start))
    edges = np.arange(0, L + BIN / 2, BIN), np.arange(0, H + BIN / 2, BIN)
    plain = mean_field(start, step, *edges)
    smooth = mean_field(start, step, *edges, kernel_sigma_m=BIN)

    inner = (slice(3, -3), slice(3, -3))                 # away from the truncated kernel
    expected = shear * smooth.z[None, :] * np.ones_like(smooth.u)
    z = (smooth.u - expected)[inner] / smooth.stderr_u[inner]
    assert np.mean(np.abs(z) < 3) > 0.98
    weights = np.exp(-0.5 * np.arange(-3, 4) ** 2)
    per_axis = np.sqrt((weights**2).sum()) / weights.sum()
    ratio = np.median(smooth.stderr_u[inner] / plain.stderr_u[inner])
    assert ratio == pytest.approx(per_axis**2, rel=0.1)
    np.testing.assert_array_equal(smooth.count, plain.count)


def test_cells_with_too_few_samples_are_empty():
    start = np.array([[0.001, 0, 0.001], [0.002, 0, 0.002], [0.007, 0, 0.001]])
    step = np.array([[1e-3, 0, 0], [3e-3, 0, 0], [5e-3, 0, 0]])
    field = mean_field(start, step, np.array([0, 0.005, 0.01]), np.array([0, 0.005]))
    np.testing.assert_array_equal(field.count, [[2], [1]])
    assert field.u[0, 0] == pytest.approx(2e-3)
    assert np.isnan(field.u[1, 0]) and np.isnan(stream_function(field)[1, 0])


def test_mean_speed_of_a_uniform_translation():
    start = np.random.default_rng(4).uniform(0, 0.02, size=(1000, 3))
    step = np.tile([3e-4, 0, -4e-4], (1000, 1))
    field = mean_field(start, step, *grid_edges(start, BIN))
    assert isinstance(field, MeanField)
    assert mean_speed(field) == pytest.approx(5e-4)


def test_tracks_follow_the_chosen_grains_at_every_frame():
    positions = np.random.default_rng(5).normal(size=(6, 8, 3))
    grain = nearest_grains(positions[0], positions[0, 5, [0, 2]])
    assert list(grain) == [5]
    track = tracks(positions, [5, 2], frames_per_cycle=2)
    assert len(track) == 12
    strobe = track[(track.phase_rad == 0) & (track.grain == 2)]
    np.testing.assert_array_equal(strobe["cycle"], [0, 1, 2])
    np.testing.assert_array_equal(strobe[["x_m", "y_m", "z_m"]], positions[0::2, 2])
    assert set(track.phase_rad) == {0, np.pi}
