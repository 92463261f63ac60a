"""Diffusion about the mean flow: known D from Gaussian steps, and none from a pure shear."""

import numpy as np
import pytest

from analysis.physics.convection import cycle_displacements, grid_edges
from analysis.physics.diffusion import (
    accumulated_paths,
    diffusion_coefficients,
    ensemble_msd,
    fluctuations,
    msd_per_grain,
)
from tests.synthetic_roll import H, L
from tests.synthetic_roll import roll_velocity as roll

BIN = 0.005                  # m


def trajectories(n_grains, n_cycles, velocity, sigma, extent=(L, H), seed=0):
    """Stroboscopic positions (cycles + 1, grains, 3), starting uniform over ``extent`` (m):
    x, z += velocity(x, z) + N(0, sigma^2) per cycle; ``sigma`` is a float or one per grain."""
    rng = np.random.default_rng(seed)
    sigma = np.broadcast_to(sigma, (n_grains,))[:, None]
    pos = np.empty((n_cycles + 1, n_grains, 3))
    pos[0] = rng.uniform([0, 0, 0], [extent[0], 0.005, extent[1]], size=(n_grains, 3))
    for n in range(n_cycles):
        u, w = velocity(pos[n, :, 0], pos[n, :, 2])
        noise = sigma * rng.normal(size=(n_grains, 2))
        pos[n + 1] = pos[n]
        pos[n + 1, :, 0] += u + noise[:, 0]
        pos[n + 1, :, 2] += w + noise[:, 1]
    return pos


def shear(rate):
    return lambda x, z: (rate * z, np.zeros_like(z))


def analyse(strobe, max_lag=20, period=None):
    """Per-grain MSD of the fluctuations. With ``period`` (m, along x and z) the start positions
    are binned modulo it, so the flow is sampled evenly with no walls to reach."""
    start, step = cycle_displacements(strobe, frames_per_cycle=1)
    edges = grid_edges(strobe, BIN)
    if period is not None:
        start = start.copy()
        start[..., 0] %= period[0]
        start[..., 2] %= period[1]
        edges = np.arange(0, period[0] + BIN / 2, BIN), np.arange(0, period[1] + BIN / 2, BIN)
    return msd_per_grain(accumulated_paths(fluctuations(start, step, *edges)), max_lag)


def test_msd_fft_equals_the_direct_average_over_time_origins():
    paths = np.cumsum(np.random.default_rng(1).normal(size=(50, 7, 2)), axis=0)
    msd = msd_per_grain(paths, max_lag=10)
    assert msd.shape == (7, 10, 2)
    for lag in (1, 4, 10):
        direct = ((paths[lag:] - paths[:-lag]) ** 2).mean(axis=0)
        np.testing.assert_allclose(msd[:, lag - 1], direct, rtol=1e-10)


def test_diffusion_of_gaussian_steps_about_a_roll_within_five_percent():
    sigma = 3e-4
    # the roll repeats every 2 L and 2 H: four counter-rotating cells, sampled evenly
    period = (2 * L, 2 * H)
    strobe = trajectories(4000, 400, roll, sigma, extent=period)
    grain_msd = analyse(strobe, max_lag=10, period=period)
    d = diffusion_coefficients(grain_msd).loc["all"]
    expected = sigma**2 / 2                              # MSD = 2 D lag per component
    for name in ("D_xx", "D_zz"):
        assert d[name] == pytest.approx(expected, rel=0.05)
        assert 0 < d[name + "_err"] < 0.01 * expected
    msd = ensemble_msd(grain_msd)
    assert msd.index.name == "lag_cycles" and msd.index[0] == 1
    np.testing.assert_allclose(msd["msd_xx"] / msd.index, 2 * expected, rtol=0.05)


def test_bootstrap_error_matches_the_spread_of_independent_runs():
    sigma = 3e-4
    runs = []
    for seed in range(20):
        steps = np.random.default_rng(seed).normal(0, sigma, size=(100, 300, 2))
        runs.append(diffusion_coefficients(msd_per_grain(accumulated_paths(steps), 10),
                                           seed=seed).loc["all"])
    d = np.array([[r["D_xx"], r["D_zz"]] for r in runs])
    err = np.array([[r["D_xx_err"], r["D_zz_err"]] for r in runs])
    pulls = (d - sigma**2 / 2) / err                 # 40 values, each ~ N(0, 1) if err is right
    assert 0.65 < pulls.std() < 1.4
    assert abs(pulls.mean()) < 0.6


def test_pure_shear_gives_no_diffusion_once_the_mean_flow_is_subtracted():
    strobe = trajectories(2000, 100, shear(0.02), sigma=0.0)
    d = diffusion_coefficients(analyse(strobe)).loc["all"]
    assert abs(d["D_xx"]) < 1e-20 and abs(d["D_zz"]) < 1e-20

    # without the subtraction, the same motion is ballistic: MSD ~ lag^2
    raw_msd = msd_per_grain(strobe[:, :, [0, 2]], max_lag=20)
    raw = ensemble_msd(raw_msd)
    exponent = np.polyfit(np.log(raw.index), np.log(raw["msd_xx"]), 1)[0]
    assert exponent == pytest.approx(2.0, abs=0.01)
    assert diffusion_coefficients(raw_msd).loc["all", "D_xx"] > 1e-6


def test_diffusion_per_region_separates_two_noise_levels():
    sigma_low, sigma_high = 2e-4, 4e-4
    rng = np.random.default_rng(2)
    upper = rng.uniform(size=4000) < 0.5
    strobe = trajectories(4000, 150, shear(0.01), np.where(upper, sigma_high, sigma_low),
                          seed=3)
    grain_msd = analyse(strobe)
    table = diffusion_coefficients(grain_msd, labels=upper)
    assert list(table.index) == [False, True]
    assert table.loc[False, "n_grains"] + table.loc[True, "n_grains"] == 4000
    for region, sigma in ((False, sigma_low), (True, sigma_high)):
        for name in ("D_xx", "D_zz"):
            assert table.loc[region, name] == pytest.approx(sigma**2 / 2, rel=0.05)
    per_region = ensemble_msd(grain_msd, labels=upper)
    assert per_region.index.names == ["region", "lag_cycles"]


def test_fit_lags_restrict_the_fit_and_need_two_lags():
    lags = np.arange(1, 11)
    grain_msd = np.stack([2 * 1e-8 * lags + 5e-9 * (lags > 5) * (lags - 5) ** 2] * 2, axis=-1)
    grain_msd = np.broadcast_to(grain_msd, (3, 10, 2))
    early = diffusion_coefficients(grain_msd, fit_lags=(1, 5), n_bootstrap=10)
    assert early.loc["all", "D_xx"] == pytest.approx(1e-8)
    assert diffusion_coefficients(grain_msd, n_bootstrap=10).loc["all", "D_xx"] > 1.5e-8
    with pytest.raises(ValueError, match="fewer than two"):
        diffusion_coefficients(grain_msd, fit_lags=(4, 4))


def test_msd_refuses_incomplete_paths():
    paths = np.zeros((10, 2, 2))
    paths[3, 1, 0] = np.nan
    with pytest.raises(ValueError, match="complete tracks"):
        msd_per_grain(paths)


def test_d_inside_the_flow_is_told_from_d_where_grains_only_rattle():
    """Cells whose mean displacement is 5 standard errors flow, cells at 0.5 do not; a grain is
    labelled by the cell of its mean position, and D of the flowing grains and of the static ones
    are each their own sigma^2 / 2 (two noise levels, one per half of the pile)."""
    from analysis.compute import _diffusion, _flowing
    from analysis.physics.convection import MeanField, flowing_cells

    x_edges, z_edges = np.linspace(0, L, 9), np.linspace(0, H, 5)
    se = np.full((8, 4), 1e-5)
    x_centre = 0.5 * (x_edges[1:] + x_edges[:-1])
    u = np.where(x_centre[:, None] < L / 2, 5.0, 0.5) * se
    fld = MeanField(x_edges, z_edges, u, np.zeros_like(u), se, se.copy(), np.full((8, 4), 50.0))
    assert flowing_cells(fld).tolist() == [[c < L / 2] * 4 for c in x_centre]

    sigma_flow, sigma_static, n = 4e-4, 1.5e-4, 4000
    rng = np.random.default_rng(4)
    left = rng.uniform(size=n) < 0.5
    strobe = trajectories(n, 150, shear(0.0), np.where(left, sigma_flow, sigma_static), seed=5)
    strobe[..., 0] = np.where(left, 0.25, 0.75) * L + (strobe[..., 0] - strobe[:1, :, 0]) # each stays in its half
    motion = _flowing(strobe, np.ones(n, bool), fld)
    assert (motion == np.where(left, "flowing", "static")).all()
    start, step = cycle_displacements(strobe, 1)
    extent = np.array([np.nanmin(strobe, axis=(0, 1)), np.nanmax(strobe, axis=(0, 1))])
    _, D, _ = _diffusion(start, step, extent, BIN, 10, np.full(n, "bulk", dtype=object), motion)
    assert {"all", "bulk", "flowing", "static"} <= set(D.index)
    for name, sigma in (("flowing", sigma_flow), ("static", sigma_static)):
        assert D.loc[name, "D_xx"] == pytest.approx(sigma**2 / 2, rel=0.08)
        assert D.loc[name, "n_grains"] == pytest.approx(n / 2, rel=0.1)
