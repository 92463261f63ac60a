"""Free surface and shear band: the surface profile h(x) per frame, its slope beta near the wall,
and the failure (localisation) angle alpha of each half cycle.

Angles are in degrees. beta > 0 when the surface rises away from the wall (height h0 + x tan
beta at distance x from the wall); alpha is the angle from the horizontal of the failure plane
through the foot of the wall, rising into the pile. Positions are arrays (frames, grains, 3) in
m, as in `analysis.physics.convection`; the wall position (m) is the x of its face, per frame.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import pandas as pd

from analysis.physics.convection import HALVES, X, Z, bin_index, half_cycle_frames


def surface_profiles(positions, radius_m, x_edges, median_bins=3):
    """Free-surface height per frame and x bin, m.

    The height of a bin is that of the highest grain top (z + radius) whose centre lies in it;
    a running median over ``median_bins`` neighbouring bins then removes isolated grains that
    stick out (bouncing or rolling on the surface). Empty bins are NaN.

    Parameters
    ----------
    positions : array (frames, grains, 3) or (grains, 3), m
    radius_m : array (grains,), m
    x_edges : uniform bin edges along x, m

    Returns
    -------
    array (frames, bins), or (bins,) for a single frame
    """
    positions = np.asarray(positions)
    single = positions.ndim == 2
    if single:
        positions = positions[None]
    n_frames, nx = len(positions), len(x_edges) - 1
    index, inside = bin_index(positions[..., X], x_edges)
    flat = (np.arange(n_frames)[:, None] * nx + index)[inside]
    top = (positions[..., Z] + np.asarray(radius_m)[None, :])[inside]
    h = np.full(n_frames * nx, -np.inf)
    np.maximum.at(h, flat, top)
    h = h.reshape(n_frames, nx)
    h[np.isneginf(h)] = np.nan
    if median_bins > 1:
        h = _running_median(h, median_bins)
    return h[0] if single else h


def surface_slope(x_m, h_m, wall_x_m, window_m, frames_per_cycle=2):
    """Slope beta of the free surface near the wall, per frame.

    A straight line h = h0 + (x - x_wall) tan beta is fitted by least squares to the bins whose
    centres lie between ``window_m = (near, far)`` m from the wall face.

    Parameters
    ----------
    x_m : array (bins,), bin centres, m
    h_m : array (frames, bins), m, from `surface_profiles`
    wall_x_m : array (frames,), wall face position, m
    window_m : (near, far) distances from the wall face, m

    Returns
    -------
    DataFrame, one row per frame: frame, cycle, phase_rad, beta_deg, beta_err_deg (standard
    error of the fit), h0_m (fitted height at the wall face), n_bins
    """
    h_m = np.atleast_2d(h_m)
    dist = np.asarray(x_m)[None, :] - np.asarray(wall_x_m, dtype=float).reshape(-1, 1)
    use = np.isfinite(h_m) & (dist >= window_m[0]) & (dist <= window_m[1])
    d, h = np.where(use, dist, 0.0), np.where(use, h_m, 0.0)
    n = use.sum(axis=1)
    sd, sh = d.sum(axis=1), h.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        sdd = (d * d).sum(axis=1) - sd * sd / n
        slope = ((d * h).sum(axis=1) - sd * sh / n) / sdd
        h0 = (sh - slope * sd) / n
        residual = np.where(use, h_m - h0[:, None] - slope[:, None] * dist, 0.0)
        slope_err = np.sqrt((residual**2).sum(axis=1) / (n - 2) / sdd)
    fitted = n >= 3
    frame = np.arange(len(h_m))
    return pd.DataFrame({
        "frame": frame,
        "cycle": frame // frames_per_cycle,
        "phase_rad": 2 * np.pi * (frame % frames_per_cycle) / frames_per_cycle,
        "beta_deg": np.where(fitted, np.degrees(np.arctan(slope)), np.nan),
        "beta_err_deg": np.where(fitted, np.degrees(slope_err / (1 + slope**2)), np.nan),
        "h0_m": np.where(fitted, h0, np.nan),
        "n_bins": n,
    })


def failure_angles(positions, wall_x_m, frames_per_cycle=2, threshold_fraction=0.25):
    """Failure (localisation) angle alpha of each half cycle.

    Method: over a half cycle (push: phase 0 -> pi, pull: pi -> 2 pi) a grain is moving when its
    x-z displacement exceeds ``threshold_fraction`` times the wall's displacement. Each grain
    is placed at the middle of its path, and the foot of the wall at the middle of the wall's
    stroke, z = 0. A plane through the foot at angle alpha splits the pile into the wedge between
    it and the wall (moving) and the rest (static); alpha is the one that misclassifies the
    fewest grains, taken midway between the angular positions of the two grains that bound it.
    Grains sliding on the free surface beyond the wedge count as misclassified, so
    ``misclassified_fraction`` says how plane-like the boundary was.

    Parameters
    ----------
    positions : array (frames, grains, 3), m
    wall_x_m : array (frames,), wall face position, m

    Returns
    -------
    DataFrame, one row per half cycle in time order: cycle, half ("push"/"pull"), alpha_deg,
    moving_fraction, misclassified_fraction
    """
    wall_x_m = np.asarray(wall_x_m, dtype=float)
    parts = []
    for half in HALVES:
        a, b = half_cycle_frames(len(positions), frames_per_cycle, half)
        step = positions[b] - positions[a]
        mid = positions[a] + 0.5 * step
        stroke = np.abs(wall_x_m[b] - wall_x_m[a])
        moving = np.hypot(step[..., X], step[..., Z]) > threshold_fraction * stroke[:, None]
        foot = 0.5 * (wall_x_m[a] + wall_x_m[b])
        angle = np.arctan2(mid[..., Z], mid[..., X] - foot[:, None])
        alpha, wrong = _best_split(angle, moving)
        parts.append(pd.DataFrame({
            "frame": a,
            "cycle": a // frames_per_cycle,
            "half": half,
            "alpha_deg": np.degrees(alpha),
            "moving_fraction": moving.mean(axis=1),
            "misclassified_fraction": wrong,
        }))
    table = pd.concat(parts).sort_values("frame", kind="stable")
    return table.drop(columns="frame").reset_index(drop=True)


def _best_split(angle, moving):
    """Per row, the threshold on ``angle`` that best separates moving (above) from static."""
    order = np.argsort(angle, axis=1)
    angle = np.take_along_axis(angle, order, axis=1)
    moving = np.take_along_axis(moving, order, axis=1)
    n_rows, n = angle.shape
    # errors when the first k grains (smallest angles) are called static: moving among them
    # plus static among the rest
    moving_below = np.zeros((n_rows, n + 1))
    np.cumsum(moving, axis=1, out=moving_below[:, 1:])
    static_above = (n - moving.sum(axis=1, keepdims=True)) - (np.arange(n + 1) - moving_below)
    errors = moving_below + static_above
    k = errors.argmin(axis=1)
    inner = (k > 0) & (k < n)
    rows = np.arange(n_rows)
    kk = np.clip(k, 1, n - 1)
    split = 0.5 * (angle[rows, kk - 1] + angle[rows, kk])
    return np.where(inner, split, np.nan), errors[rows, k] / n


def _running_median(h, size):
    half = size // 2
    padded = np.pad(h, ((0, 0), (half, half)), constant_values=np.nan)
    windows = np.lib.stride_tricks.sliding_window_view(padded, size, axis=1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN windows beyond the pile
        smooth = np.nanmedian(windows, axis=2)
    return np.where(np.isfinite(h), smooth, np.nan)


def shear_band_angles(positions, wall_x_m, frames_per_cycle=2, bin_m=None, reach_m=None,
                      min_count=2):
    """Failure angle of each half cycle from the localisation of the shear strain.

    Method: the displacements of the half cycle are binned by start position (cells of `bin_m`,
    default 1.5 median spacings of the grains); the shear strain |du/dz + dw/dx| of that field
    peaks on the band. In each column within `reach_m` of the foot of the wall (default the
    pile's height), the band is at the cell of largest shear strain (`half_cycle_strains`); the
    plane through the foot z = (x - foot) tan(alpha) is fitted to those points by least squares.
    Unlike `failure_angles`, no displacement threshold enters.

    Returns a DataFrame, one row per half cycle in time order: cycle, half, alpha_strain_deg
    (NaN when fewer than 3 columns hold a band).
    """
    rows = []
    for s in half_cycle_strains(positions, wall_x_m, frames_per_cycle, bin_m, reach_m, min_count):
        alpha = np.nan
        if len(s.band_columns) >= 3:
            xc = 0.5 * (s.x_edges[1:] + s.x_edges[:-1])
            zc = 0.5 * (s.z_edges[1:] + s.z_edges[:-1])
            d, band = xc[s.band_columns] - s.foot_m, zc[s.band_rows]
            alpha = float(np.degrees(np.arctan2(np.dot(d, band), np.dot(d, d))))
        rows.append({"frame": s.start, "cycle": s.start // frames_per_cycle, "half": s.half,
                     "alpha_strain_deg": alpha})
    table = pd.DataFrame(rows).sort_values("frame", kind="stable")
    return table.drop(columns="frame").reset_index(drop=True)


@dataclass(frozen=True)
class HalfCycleStrain:
    """The strain of one half cycle (frames `start` -> `end`) on a grid of cells [ix, iz].

    gamma: |du/dz + dw/dx|, the shear strain on the x-z axes that locates the band;
    max_shear: sqrt((du/dx - dw/dz)^2 + (du/dz + dw/dx)^2), the engineering shear strain of
    the plane of largest shear whatever its orientation (gamma of a simple shear along a band
    at any angle); both dimensionless, over the half cycle, NaN where a cell has too few grains.
    band_columns, band_rows: the band, the cell of largest gamma of each column within the reach
    of the foot of the wall (foot_m, the middle of the wall's stroke) that is sheared at all. cell: flat index
    ix * nz + iz of each grain's start cell, -1 for a grain missing from either frame.
    """

    half: str
    start: int
    end: int
    x_edges: np.ndarray
    z_edges: np.ndarray
    foot_m: float
    gamma: np.ndarray
    max_shear: np.ndarray
    band_columns: np.ndarray
    band_rows: np.ndarray
    cell: np.ndarray


def half_cycle_strains(positions, wall_x_m, frames_per_cycle=2, bin_m=None, reach_m=None,
                       min_count=2) -> list[HalfCycleStrain]:
    """The strain field and shear band of every half cycle, push ones first, each in time
    order; parameters as `shear_band_angles`."""
    positions = np.asarray(positions, dtype=float)
    wall_x_m = np.asarray(wall_x_m, dtype=float)
    xz = positions[..., [X, Z]]
    top = float(np.nanmax(xz[0, :, 1]))
    if bin_m is None:
        bin_m = 1.5 * np.sqrt((np.nanmax(xz[0, :, 0]) - np.nanmin(xz[0, :, 0])) * top / xz.shape[1])
    reach = top if reach_m is None else float(reach_m)
    x_edges = np.arange(np.nanmin(xz[..., 0]), np.nanmax(xz[..., 0]) + bin_m, bin_m)
    z_edges = np.arange(0.0, np.nanmax(xz[..., 1]) + bin_m, bin_m)
    nx, nz = len(x_edges) - 1, len(z_edges) - 1
    xc = 0.5 * (x_edges[1:] + x_edges[:-1])
    out = []
    for half in HALVES:
        a_frames, b_frames = half_cycle_frames(len(positions), frames_per_cycle, half)
        for a, b in zip(a_frames, b_frames):
            start, step = xz[a], xz[b] - xz[a]
            ok = np.isfinite(start).all(axis=1) & np.isfinite(step).all(axis=1)
            ix = np.clip(np.searchsorted(x_edges, start[ok, 0], side="right") - 1, 0, nx - 1)
            iz = np.clip(np.searchsorted(z_edges, start[ok, 1], side="right") - 1, 0, nz - 1)
            cell = ix * nz + iz
            count = np.bincount(cell, minlength=nx * nz)
            with np.errstate(invalid="ignore", divide="ignore"):
                u = np.bincount(cell, step[ok, 0], nx * nz) / count
                w = np.bincount(cell, step[ok, 1], nx * nz) / count
            u[count < min_count] = np.nan
            w[count < min_count] = np.nan
            u, w = u.reshape(nx, nz), w.reshape(nx, nz)
            shear = np.gradient(u, bin_m, axis=1) + np.gradient(w, bin_m, axis=0)
            normal = np.gradient(u, bin_m, axis=0) - np.gradient(w, bin_m, axis=1)
            gamma = np.abs(shear)
            foot = 0.5 * (wall_x_m[a] + wall_x_m[b])
            dx = xc - foot
            with np.errstate(invalid="ignore"):
                sheared = np.nan_to_num(gamma).max(axis=1) > 0
            cols = np.flatnonzero((dx > 0) & (dx <= reach) & sheared)
            rows = np.nanargmax(gamma[cols], axis=1) if len(cols) else np.zeros(0, int)
            grain_cell = np.full(len(start), -1)
            grain_cell[ok] = cell
            out.append(HalfCycleStrain(half, int(a), int(b), x_edges, z_edges, float(foot), gamma,
                                       np.hypot(normal, shear), cols, rows, grain_cell))
    return out
