"""Mean flow of the pile per cycle: stroboscopic displacements, the Eulerian mean displacement
field on an x-z grid, its stream function and divergence, and Lagrangian tracks.

Positions are arrays (frames, grains, 3) in metres, columns (x, y, z), grains ordered by id.
Frame 0 is at phase 0 (wall pulled back); there are ``frames_per_cycle`` frames per cycle, evenly
spaced in phase, so with the default 2 the odd frames are the pushed extreme (phase pi).
Displacements "per cycle" compare frames of the same phase in successive cycles. Grids are
uniform, given by their cell edges; fields are arrays indexed [ix, iz].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy.integrate import cumulative_trapezoid
from scipy.ndimage import correlate1d
from scipy.spatial import cKDTree

X, Y, Z = 0, 1, 2
HALVES = ("push", "pull")


def cycle_displacements(positions, frames_per_cycle=2, phase_index=0):
    """Each grain's displacement over one cycle, from frames of the same phase.

    Parameters
    ----------
    positions : array (frames, grains, 3), m
    frames_per_cycle : frames per cycle, frame 0 at phase 0
    phase_index : which frame of the cycle to compare (0: pulled back, phase 0)

    Returns
    -------
    start : array (cycles, grains, 3), m, position at the start of each cycle
    step : array (cycles, grains, 3), m per cycle, displacement over that cycle
    """
    strobe = positions[phase_index::frames_per_cycle]
    return strobe[:-1], np.diff(strobe, axis=0)


def half_cycle_frames(n_frames, frames_per_cycle=2, half="push"):
    """Frame indices (start, end) of each half cycle.

    "push" runs from phase 0 to pi (wall moving toward +x), "pull" from pi to 2 pi.
    """
    if frames_per_cycle % 2:
        raise ValueError(
            f"frames_per_cycle={frames_per_cycle} has no frame at phase pi; half cycles need an "
            "even number of frames per cycle"
        )
    if half not in HALVES:
        raise ValueError(f"half must be one of {HALVES}, not {half!r}")
    k, mid = frames_per_cycle, frames_per_cycle // 2
    first = np.arange(0 if half == "push" else mid, n_frames, k)
    first = first[first + mid < n_frames]
    return first, first + mid


def half_cycle_displacements(positions, frames_per_cycle=2, half="push"):
    """Each grain's displacement over the push (phase 0 -> pi) or pull (pi -> 2 pi) half cycles.

    Returns (start, step): arrays (half cycles, grains, 3) in m, as `cycle_displacements`.
    """
    a, b = half_cycle_frames(len(positions), frames_per_cycle, half)
    start = positions[a]
    return start, positions[b] - start


def default_bin_size(radius_m, diameters=2.5):
    """Grid spacing in m: ``diameters`` median grain diameters."""
    return diameters * 2.0 * float(np.median(radius_m))


def grid_edges(points, bin_size_m):
    """Uniform x and z cell edges (m) covering ``points`` (..., 3), aligned on x = 0 and z = 0."""
    def edges(values):
        lo, hi = np.nanmin(values), np.nanmax(values)
        return bin_size_m * np.arange(np.floor(lo / bin_size_m), np.floor(hi / bin_size_m) + 2)

    return edges(points[..., X]), edges(points[..., Z])


def grid_spacing(edges):
    """Spacing of uniform edges, m; ValueError if they are not uniform."""
    steps = np.diff(edges)
    if len(steps) == 0 or not np.allclose(steps, steps[0], rtol=1e-9, atol=0):
        raise ValueError("grid edges must be uniform and at least two; build them with grid_edges")
    return float(steps[0])


def bin_index(values, edges):
    """Index of the uniform bin holding each value, and whether it lies inside the edges."""
    spacing = grid_spacing(edges)
    index = np.floor((values - edges[0]) / spacing).astype(np.intp)
    inside = (index >= 0) & (index < len(edges) - 1)
    return index, inside


def cell_index(x, z, x_edges, z_edges):
    """Flat cell index ``ix * nz + iz`` of each point, and whether it lies inside the grid."""
    ix, in_x = bin_index(x, x_edges)
    iz, in_z = bin_index(z, z_edges)
    return ix * (len(z_edges) - 1) + iz, in_x & in_z


@dataclass(frozen=True)
class MeanField:
    """Mean displacement per cycle on an x-z grid.

    ``u``, ``w`` (x and z components) and their standard errors ``stderr_u``, ``stderr_w`` are
    in m per cycle, NaN in cells with too few samples; ``count`` is the number of samples
    (displacements) whose start position lies in the cell. Arrays are (nx, nz).
    """

    x_edges: np.ndarray
    z_edges: np.ndarray
    u: np.ndarray
    w: np.ndarray
    stderr_u: np.ndarray
    stderr_w: np.ndarray
    count: np.ndarray

    @property
    def x(self):
        """Cell centres along x, m."""
        return 0.5 * (self.x_edges[1:] + self.x_edges[:-1])

    @property
    def z(self):
        """Cell centres along z, m."""
        return 0.5 * (self.z_edges[1:] + self.z_edges[:-1])


def mean_field(start, step, x_edges, z_edges, kernel_sigma_m=None, min_count=2):
    """Eulerian mean of displacements, binned by start position on an x-z grid.

    Parameters
    ----------
    start, step : arrays (..., 3), m and m per cycle (from `cycle_displacements` or
        `half_cycle_displacements`); samples with a non-finite value are left out
    x_edges, z_edges : uniform cell edges, m
    kernel_sigma_m : optional Gaussian coarse-graining width, m. Each cell then averages the
        samples of its neighbours too, weighted by a Gaussian of the distance between cell
        centres (truncated at 3 sigma): positions are resolved to the cell, so use a width of
        at least one cell. The standard error uses the effective sample count
        (sum w)^2 / sum w^2.
    min_count : cells with fewer (effective) samples are NaN

    Returns
    -------
    MeanField
    """
    xs, zs = start[..., X].ravel(), start[..., Z].ravel()
    du, dw = step[..., X].ravel(), step[..., Z].ravel()
    cell, keep = cell_index(xs, zs, x_edges, z_edges)
    keep &= np.isfinite(du) & np.isfinite(dw)
    cell, du, dw = cell[keep], du[keep], dw[keep]
    shape = (len(x_edges) - 1, len(z_edges) - 1)

    def total(weights=None):
        return np.bincount(cell, weights, minlength=shape[0] * shape[1]).reshape(shape)

    count = total()
    sums = [count.astype(float), total(du), total(dw), total(du * du), total(dw * dw)]
    n_squared = sums[0]
    if kernel_sigma_m is not None:
        kernels = [_gaussian_weights(kernel_sigma_m / grid_spacing(e))
                   for e in (x_edges, z_edges)]
        n_squared = _smooth(sums[0], [k * k for k in kernels])
        sums = [_smooth(s, kernels) for s in sums]
    n, su, sw, suu, sww = sums
    with np.errstate(invalid="ignore", divide="ignore"):
        n_eff = np.where(n_squared > 0, n * n / n_squared, 0.0)
        occupied = n_eff >= min_count
        u, w = su / n, sw / n
        correction = n_eff / (n_eff - 1)
        var_u = np.clip(suu / n - u * u, 0, None) * correction
        var_w = np.clip(sww / n - w * w, 0, None) * correction
        stderr_u, stderr_w = np.sqrt(var_u / n_eff), np.sqrt(var_w / n_eff)
    masked = [np.where(occupied, a, np.nan) for a in (u, w, stderr_u, stderr_w)]
    return MeanField(np.asarray(x_edges, float), np.asarray(z_edges, float), *masked, count)


def stream_function(field):
    """Stream function psi (nx, nz) of the mean field, m^2 per cycle, with u = dpsi/dz and
    w = -dpsi/dx (the paper's Eq. 7 with its vertical axis called z).

    Method: trapezoidal integration between cell centres along two paths from the first cell
    (smallest x and z, the foot of the wall, where psi = 0): along z first, then x, and along x
    first, then z; psi is their mean. Both paths agree for a divergence-free field, and the mean
    halves the path dependence otherwise. Empty cells carry no flux (u = w = 0) and come back
    NaN. psi > 0 inside the roll the paper predicts: up and away from the wall along the shear
    band, back along the free surface and down along the wall.
    """
    dx, dz = grid_spacing(field.x_edges), grid_spacing(field.z_edges)
    u, w = np.nan_to_num(field.u), np.nan_to_num(field.w)
    floor_then_up = (-cumulative_trapezoid(w[:, 0], dx=dx, initial=0)[:, None]
                     + cumulative_trapezoid(u, dx=dz, axis=1, initial=0))
    wall_then_out = (cumulative_trapezoid(u[0, :], dx=dz, initial=0)[None, :]
                     - cumulative_trapezoid(w, dx=dx, axis=0, initial=0))
    psi = 0.5 * (floor_then_up + wall_then_out)
    return np.where(np.isfinite(field.u), psi, np.nan)


def divergence(field):
    """du/dx + dw/dz (nx, nz) per cycle (m per cycle per m), central differences; NaN next
    to empty cells."""
    (dudx, _), (_, dwdz) = _gradients(field)
    return dudx + dwdz


def divergence_ratio(field):
    """RMS divergence over the RMS norm of the velocity gradient, over cells where both are
    finite: 0 for an incompressible flow, about 0.7 for pure noise, sqrt(2) for an isotropic
    compression."""
    (dudx, dudz), (dwdx, dwdz) = _gradients(field)
    div2 = (dudx + dwdz) ** 2
    norm2 = dudx**2 + dudz**2 + dwdx**2 + dwdz**2
    ok = np.isfinite(div2) & np.isfinite(norm2)
    return float(np.sqrt(div2[ok].mean() / norm2[ok].mean()))


def mean_speed(field):
    """Mean magnitude of the mean displacement over occupied cells, m per cycle."""
    return float(np.nanmean(np.hypot(field.u, field.w)))


def tracks(positions, grains, frames_per_cycle=2):
    """Lagrangian tracks of the chosen grains at every frame.

    Returns a DataFrame with columns frame, cycle, phase_rad, grain, x_m, y_m, z_m; select
    ``phase_rad == 0`` for the stroboscopic track (paper Fig. 13), keep both extremes for the
    push and pull strokes (Fig. 16).
    """
    grains = np.atleast_1d(np.asarray(grains))
    n_frames = len(positions)
    chosen = positions[:, grains, :].reshape(-1, 3)
    frame = np.repeat(np.arange(n_frames), len(grains))
    return pd.DataFrame({
        "frame": frame,
        "cycle": frame // frames_per_cycle,
        "phase_rad": 2 * np.pi * (frame % frames_per_cycle) / frames_per_cycle,
        "grain": np.tile(grains, n_frames),
        "x_m": chosen[:, X],
        "y_m": chosen[:, Y],
        "z_m": chosen[:, Z],
    })


def nearest_grains(frame_positions, points_xz):
    """Index of the grain nearest to each (x, z) point (m) in one frame (grains, 3)."""
    tree = cKDTree(frame_positions[:, [X, Z]])
    return tree.query(np.atleast_2d(points_xz))[1]


def _gaussian_weights(sigma_cells):
    half = max(1, int(np.ceil(3 * sigma_cells)))
    k = np.arange(-half, half + 1)
    return np.exp(-0.5 * (k / sigma_cells) ** 2)


def _smooth(values, kernels):
    for axis, kernel in enumerate(kernels):
        values = correlate1d(values, kernel, axis=axis, mode="constant", cval=0.0)
    return values


def _gradients(field):
    dx, dz = grid_spacing(field.x_edges), grid_spacing(field.z_edges)
    return np.gradient(field.u, dx, dz), np.gradient(field.w, dx, dz)


FLOWING_SE = 3.0  # a cell flows when its mean displacement exceeds this many standard errors


def flowing_cells(fld: MeanField, n_se: float = FLOWING_SE) -> np.ndarray:
    """Cells (nx, nz) of a mean field whose mean displacement per cycle exceeds `n_se` of its
    standard errors: where grains flow (the roll, the surface flow), as against where they only
    rattle. Empty cells are not flowing."""
    speed = np.hypot(fld.u, fld.w)
    se = np.hypot(fld.stderr_u, fld.stderr_w)
    with np.errstate(invalid="ignore"):
        return np.isfinite(speed) & np.isfinite(se) & (speed > n_se * se)
