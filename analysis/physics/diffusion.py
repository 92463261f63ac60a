"""Diffusion about the mean flow: fluctuations of the per-cycle displacements, their
accumulated paths, the mean squared displacement against lag (FFT algorithm) and the diffusion
coefficients D_xx, D_zz in m^2 per cycle.

The mean flow must come out first: a shear left in the displacements makes the motion look
superdiffusive (MSD growing as lag^2). Components are (x, z) throughout; y, the thin direction,
is left out.
"""

from __future__ import annotations

from functools import reduce

import numpy as np
import pandas as pd
from scipy import fft
from scipy.ndimage import distance_transform_edt

from analysis.physics.convection import X, Z, bin_index, grid_spacing

# det of the normalised moment matrix for samples spread uniformly over a cell: 1/144
_MIN_MOMENT_DET = 1e-4


def fluctuations(start, step, x_edges, z_edges, min_count=10):
    """Fluctuation of each per-cycle displacement about the local mean flow.

    The local mean flow is a linear fit of the displacements against the start position within
    each grid cell (displacement = a + b (x - x_c) + c (z - z_c)), evaluated at the sample's start
    position, so a flow linear across a cell (a shear band) leaves no residual. A cell with fewer
    than ``min_count`` samples, or with samples too close to a line for a fit, uses the fit of
    the nearest cell that has one; so do samples outside the grid.

    The fit includes each grain's own steps, which takes part of its motion away: D comes out
    low by up to about 3 max_lag / N, N the samples per cell (1.5 % for lags up to 10 and 2000
    samples per cell). Keep the lags short compared with the samples per cell.

    Parameters
    ----------
    start, step : arrays (cycles, grains, 3), m and m per cycle, from `cycle_displacements`
    x_edges, z_edges : uniform cell edges, m (e.g. those of the mean field)

    Returns
    -------
    array (cycles, grains, 2): x and z fluctuations, m per cycle
    """
    nx, nz = len(x_edges) - 1, len(z_edges) - 1
    x, z = start[..., X].ravel(), start[..., Z].ravel()
    ix = np.clip(bin_index(x, x_edges)[0], 0, nx - 1)
    iz = np.clip(bin_index(z, z_edges)[0], 0, nz - 1)
    cell = ix * nz + iz
    xi = (x - x_edges[0]) / grid_spacing(x_edges) - (ix + 0.5)
    zeta = (z - z_edges[0]) / grid_spacing(z_edges) - (iz + 0.5)
    design = (None, xi, zeta)                           # None: the constant regressor 1
    components = (step[..., X].ravel(), step[..., Z].ravel())

    def total(*factors):
        factors = [f for f in factors if f is not None]
        weights = reduce(np.multiply, factors) if factors else None
        return np.bincount(cell, weights, minlength=nx * nz)

    moments = np.empty((nx * nz, 3, 3))
    for i in range(3):
        for j in range(i, 3):
            moments[:, i, j] = moments[:, j, i] = total(design[i], design[j])
    rhs = np.stack([np.stack([total(d, c) for c in components], axis=1) for d in design], axis=1)

    n = moments[:, 0, 0]
    fit = n >= max(min_count, 3)
    fit[fit] = np.linalg.det(moments[fit] / n[fit, None, None]) > _MIN_MOMENT_DET
    if not fit.any():
        raise ValueError(f"no grid cell holds {min_count} samples spread enough for a fit; "
                         "use larger cells or more cycles")
    coef = np.zeros((nx * nz, 3, 2))
    coef[fit] = np.linalg.solve(moments[fit], rhs[fit])

    # a cell without its own fit takes the nearest cell's, re-centred on its own centre
    src_x, src_z = distance_transform_edt(~fit.reshape(nx, nz), return_distances=False,
                                          return_indices=True)
    offset_x = (np.arange(nx)[:, None] - src_x).ravel()[:, None]
    offset_z = (np.arange(nz)[None, :] - src_z).ravel()[:, None]
    coef = coef[(src_x * nz + src_z).ravel()]
    coef[:, 0] += coef[:, 1] * offset_x + coef[:, 2] * offset_z

    out = np.empty(start.shape[:-1] + (2,))
    for k, c in enumerate(components):
        local_mean = coef[cell, 0, k] + coef[cell, 1, k] * xi + coef[cell, 2, k] * zeta
        out[..., k] = (c - local_mean).reshape(start.shape[:-1])
    return out


def accumulated_paths(fluct):
    """Accumulated fluctuation paths (cycles + 1, grains, 2), m, starting at 0."""
    paths = np.zeros((fluct.shape[0] + 1,) + fluct.shape[1:])
    np.cumsum(fluct, axis=0, out=paths[1:])
    return paths


def msd_per_grain(paths, max_lag=100):
    """Mean squared displacement of each grain's path against lag, FFT algorithm.

    Parameters
    ----------
    paths : array (cycles + 1, grains, 2), m, e.g. from `accumulated_paths`; must be finite
    max_lag : largest lag in cycles (clipped to the path length minus one); lag 0 is left out

    Returns
    -------
    array (grains, lags, 2): MSD in m^2 of the x and z components at lags 1 .. max_lag,
    averaged over all time origins of each grain.
    """
    paths = np.asarray(paths, dtype=float)
    if not np.isfinite(paths).all():
        raise ValueError("paths contain NaN or inf; the FFT algorithm needs complete tracks")
    n = len(paths)
    lags = np.arange(1, min(max_lag, n - 1) + 1)
    size = fft.next_fast_len(2 * n)
    spectrum = fft.rfft(paths, n=size, axis=0)
    # sum_k r_k r_{k+m}: the autocorrelation of the zero-padded series
    autocorr = fft.irfft(spectrum * spectrum.conj(), n=size, axis=0)[lags]
    cum = np.zeros((n + 1,) + paths.shape[1:])
    np.cumsum(paths**2, axis=0, out=cum[1:])
    squares = cum[n - lags] + cum[n] - cum[lags]
    msd = (squares - 2 * autocorr) / (n - lags)[:, None, None]
    return np.moveaxis(np.clip(msd, 0, None), 0, 1)


def ensemble_msd(grain_msd, labels=None):
    """Ensemble MSD: the mean of `msd_per_grain` over grains, overall or per region.

    Returns a DataFrame with columns msd_xx, msd_zz (m^2) indexed by lag_cycles, or by
    (region, lag_cycles) if ``labels`` (one per grain: a boolean mask or integer labels) is given.
    """
    lags = pd.RangeIndex(1, grain_msd.shape[1] + 1, name="lag_cycles")
    if labels is None:
        mean = grain_msd.mean(axis=0)
        return pd.DataFrame({"msd_xx": mean[:, 0], "msd_zz": mean[:, 1]}, index=lags)
    labels = np.asarray(labels)
    frames = {r: ensemble_msd(grain_msd[labels == r]) for r in np.unique(labels)}
    return pd.concat(frames, names=["region"])


def diffusion_coefficients(grain_msd, labels=None, fit_lags=None, n_bootstrap=200, seed=0):
    """D_xx, D_zz in m^2 per cycle from MSD = 2 D lag + c per component.

    The ensemble MSD is fitted by least squares, with an intercept c (which takes up any
    position noise), over the lags ``fit_lags = (first, last)`` in cycles (default all).
    The uncertainty is the standard deviation over ``n_bootstrap`` resamplings of whole grains
    with replacement; it assumes grains independent, so it is a lower bound where neighbours
    move together.

    Returns a DataFrame with columns D_xx, D_xx_err, D_zz, D_zz_err, n_grains, one row
    ("all") or one per region of ``labels`` (one per grain: a boolean mask or integer labels).
    """
    lags = np.arange(1, grain_msd.shape[1] + 1)
    first, last = fit_lags if fit_lags is not None else (1, lags[-1])
    window = (lags >= first) & (lags <= last)
    if window.sum() < 2:
        raise ValueError(f"fit_lags={fit_lags} holds fewer than two of the lags 1..{lags[-1]}")
    lags, grain_msd = lags[window], grain_msd[:, window]
    if labels is None:
        groups = {"all": grain_msd}
    else:
        labels = np.asarray(labels)
        groups = {r: grain_msd[labels == r] for r in np.unique(labels)}
    rng = np.random.default_rng(seed)
    rows = {}
    for region, msd in groups.items():
        n = len(msd)
        weights = rng.multinomial(n, np.full(n, 1.0 / n), size=n_bootstrap) / n
        d = _slope(lags, msd.mean(axis=0)) / 2
        d_boot = _slope(lags, np.tensordot(weights, msd, axes=1)) / 2
        err = d_boot.std(axis=0, ddof=1)
        rows[region] = {"D_xx": d[0], "D_xx_err": err[0], "D_zz": d[1], "D_zz_err": err[1],
                        "n_grains": n}
    return pd.DataFrame.from_dict(rows, orient="index").rename_axis("region")


def _slope(lags, msd):
    """Least-squares slope of msd (..., lags, 2) against lags, per component."""
    centred = lags - lags.mean()
    return np.einsum("l,...lk->...k", centred, msd) / (centred @ centred)
