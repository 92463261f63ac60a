"""Packing of a pile in the x-z plane: local hexatic order |psi6| (freud) and area fraction.

freud's boxes are periodic. A finite pile is placed in a box larger than the pile by twice its
largest extent, so that every periodic image of a grain lies farther from any grain than the
whole pile does: the 6 nearest neighbours are always real grains, whatever their distance.
"""
from __future__ import annotations

import freud
import numpy as np
from scipy.spatial import cKDTree

NEIGHBOURS = 6


def _points(x_m, z_m) -> np.ndarray:
    x, z = np.asarray(x_m, dtype=float).ravel(), np.asarray(z_m, dtype=float).ravel()
    if x.shape != z.shape:
        raise ValueError(f"x_m has {x.size} values and z_m {z.size}: they must pair up")
    if x.size <= NEIGHBOURS:
        raise ValueError(f"{x.size} grains: |psi6| needs more than {NEIGHBOURS}")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(z))):
        raise ValueError("x_m and z_m must be finite")
    return np.column_stack([x, z, np.zeros_like(x)])


def hexatic_order(x_m, z_m) -> np.ndarray:
    """|psi6| of every grain over its 6 nearest neighbours in the x-z plane (1: a perfect
    triangular environment; about 0.35 for a uniform random gas)."""
    pts = _points(x_m, z_m)
    lo, hi = pts[:, :2].min(axis=0), pts[:, :2].max(axis=0)
    extent = hi - lo
    side = extent + 2 * max(extent.max(), 1e-12)
    pts[:, :2] -= (lo + hi) / 2
    box = freud.box.Box(Lx=side[0], Ly=side[1], is2D=True)
    op = freud.order.Hexatic(k=6)
    op.compute(system=(box, pts), neighbors={"num_neighbors": NEIGHBOURS})
    return np.abs(np.asarray(op.particle_order, dtype=complex)).astype(float)


def psi6_mean(x_m, z_m) -> float:
    """Mean over grains of |psi6|: at or below 0.5 is a disordered pile, 1 a perfect crystal."""
    return float(hexatic_order(x_m, z_m).mean())


def area_fraction(x_m, z_m, radius_m, window_m: tuple[float, float, float, float],
                  resolution: int = 20) -> float:
    """Fraction of the window (x0, x1, z0, z1 in m) covered by the grains' disks.

    Sampled on a grid of `resolution` points per smallest diameter; disks cut by the window's
    edges count for their part inside. Choose a window inside the pile (away from the free
    surface and the walls) for the bulk packing fraction.
    """
    x0, x1, z0, z1 = (float(v) for v in window_m)
    if not (x1 > x0 and z1 > z0):
        raise ValueError(f"window_m = {window_m!r}: must be (x0, x1, z0, z1) with x1 > x0 and z1 > z0")
    r = np.asarray(radius_m, dtype=float).ravel()
    centres = _points(x_m, z_m)[:, :2]
    if r.shape != (len(centres),) or np.any(r <= 0):
        raise ValueError("radius_m must give one radius > 0 per grain")
    step = 2 * r.min() / resolution
    gx = np.arange(x0 + step / 2, x1, step)
    gz = np.arange(z0 + step / 2, z1, step)
    grid = np.column_stack([a.ravel() for a in np.meshgrid(gx, gz, indexing="ij")])
    pairs = cKDTree(grid).sparse_distance_matrix(cKDTree(centres), r.max(), output_type="coo_matrix")
    inside = pairs.data < r[pairs.col]
    covered = np.zeros(len(grid), dtype=bool)
    covered[pairs.row[inside]] = True
    return float(covered.mean())
