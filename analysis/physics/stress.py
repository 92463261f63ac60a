"""Coarse-grained density, momentum and stress of a one-grain layer, and the mobilised friction.

The coarse-graining follows Goldhirsch (2010) and Weinhart et al. (2012, "From discrete
particles to continuum fields near a boundary", the MercuryCG method), in the x-z plane of a
layer of thickness t (m). The kernel phi(x, z) = g(x) g(z) is a Gaussian of standard deviation
w, cut at 3w along each axis, normalised so that its integral over the plane is 1 (units
1/m^2); dividing by t turns the areal fields into the 3D fields of the layer:

    density          rho(r)   = sum_i m_i phi(r - r_i) / t                              kg/m^3
    momentum         p(r)     = sum_i m_i v_i phi(r - r_i) / t                          kg/(m^2 s)
    velocity         V(r)     = p / rho                                                 m/s
    contact stress   s_c(r)   = sum_(i,j) f_ij (x) r_ij  int_0^1 phi(r - r_i + s r_ij) ds / t
    boundary stress  s_b(r)   = sum_(i,k) f_ik (x) b_ik  int_0^1 phi(r - r_i + s b_ik) ds / t
    kinetic stress   s_k(r)   = sum_i m_i v'_i (x) v'_i phi(r - r_i) / t,  v'_i = v_i - V(r)

with f_ij the force on grain i from grain j, r_ij = r_i - r_j (each contact once), f_ik the
force of a wall on grain i, b_ik = r_i - c_ik the branch from the contact point c_ik to the
grain centre. Stress is in Pa, compression positive (a repulsive contact gives a positive
normal stress), sigma_ab = sum f_a branch_b: sigma_xz comes from x forces, sigma_zx from z forces.
The branch integrals use Gauss-Legendre quadrature. Every point of a sum (a grain, or a
quadrature point of a branch) is assigned linearly to a mesh of spacing h = w/4, which keeps
its weight and centroid, and the mesh is smoothed by g at the cell centres, one axis after the
other (sparse products). The assignment widens a point by h^2/6 in variance, which the
Gaussian of the smoothing takes off, so a point spreads as phi within 1-2% of its peak;
a frame costs O(points + mesh nodes x kernel reach), not O(points x cells in reach).

Mobilised friction from the principal stresses s1 >= s2 of (sigma_xx, sigma_zz, sigma_xz):
sin(phi_mob) = (s1 - s2) / (s1 + s2); the failure region is where phi_mob reaches the bulk
friction angle phi.

Columns expected (DataFrames, dicts of arrays or structured arrays; SI):
    grains: x, z, vx, vz, mass (kg; in this project's decks m = rho_grain pi r^2 t)
    pairs:  x_i, z_i, x_j, z_j, fx, fz (force on i from j), as read by analysis/io/contacts.py
    walls:  x, z (grain centre), cx, cz (contact point), fx, fz (force on the grain)
"""
from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..errors import AnalysisError

CUTOFF_WIDTHS = 3.0  # the Gaussian is cut at this many standard deviations
MESH_PER_WIDTH = 4  # deposit mesh nodes per kernel width
GRAIN_COLUMNS = ("x", "z", "vx", "vz", "mass")
PAIR_COLUMNS = ("x_i", "z_i", "x_j", "z_j", "fx", "fz")
WALL_COLUMNS = ("x", "z", "cx", "cz", "fx", "fz")
STRESS_FIELDS = ("sigma_xx", "sigma_xz", "sigma_zx", "sigma_zz")
FIELDS = ("density_kg_m3", "momentum_x", "momentum_z", "velocity_x", "velocity_z", *STRESS_FIELDS,
          "kinetic_xx", "kinetic_xz", "kinetic_zz")


class StressInputError(AnalysisError, ValueError):
    """An argument of the coarse-graining that breaks a rule (the message names it)."""


def _check_positive(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise StressInputError(f"{name} = {value!r}: must be a number > 0") from None
    if not (math.isfinite(v) and v > 0):
        raise StressInputError(f"{name} = {value!r}: must be a finite number > 0")
    return v


@dataclass(frozen=True)
class Grid:
    """Cell centres of a uniform grid in the x-z plane and the kernel over it, all in m.

    x_m, z_m: increasing, evenly spaced cell centres (at least 2 each).
    width_m: the Gaussian's standard deviation w (cut at 3w).
    thickness_m: the layer thickness t.
    quadrature_points: Gauss-Legendre points along each branch; 2 or more per kernel width
        along the longest branch keeps the quadrature error small.
    """

    x_m: np.ndarray
    z_m: np.ndarray
    width_m: float
    thickness_m: float
    quadrature_points: int = 4

    def __post_init__(self):
        for name in ("x_m", "z_m"):
            axis = np.asarray(getattr(self, name), dtype=np.float64)
            if axis.ndim != 1 or axis.size < 2:
                raise StressInputError(f"Grid.{name} has shape {axis.shape}: must be 1D with at least 2 cell centres")
            step = np.diff(axis)
            if not (np.all(step > 0) and np.allclose(step, step[0], rtol=1e-9, atol=0)):
                raise StressInputError(f"Grid.{name} must be increasing and evenly spaced")
            object.__setattr__(self, name, axis)
        _check_positive("Grid.width_m", self.width_m)
        _check_positive("Grid.thickness_m", self.thickness_m)
        if not (isinstance(self.quadrature_points, (int, np.integer)) and 1 <= self.quadrature_points <= 64):
            raise StressInputError(f"Grid.quadrature_points = {self.quadrature_points!r}: must be an integer within [1, 64]")

    @property
    def shape(self) -> tuple[int, int]:
        """(nz, nx), the shape of every field."""
        return self.z_m.size, self.x_m.size

    @property
    def cell_m(self) -> tuple[float, float]:
        """Cell sizes (dx, dz) in m."""
        return float(self.x_m[1] - self.x_m[0]), float(self.z_m[1] - self.z_m[0])


def make_grid(x_range_m: tuple[float, float], z_range_m: tuple[float, float], *, diameter_m: float,
              cell_diameters: float, width_diameters: float, thickness_m: float,
              quadrature_points: int = 4) -> Grid:
    """A grid of square cells covering x_range_m x z_range_m (m), sizes given in grain diameters.

    cell_diameters: cell size in diameters; width_diameters: kernel width w in diameters.
    """
    d = _check_positive("diameter_m", diameter_m)
    cell = _check_positive("cell_diameters", cell_diameters) * d
    width = _check_positive("width_diameters", width_diameters) * d
    axes = []
    for name, (lo, hi) in (("x_range_m", x_range_m), ("z_range_m", z_range_m)):
        if not (math.isfinite(lo) and math.isfinite(hi) and hi - lo >= cell):
            raise StressInputError(f"{name} = ({lo}, {hi}): must be finite and span at least one cell ({cell:g} m)")
        n = math.floor((hi - lo) / cell + 1e-9)
        axes.append(lo + cell * (np.arange(max(n, 2)) + 0.5))
    return Grid(axes[0], axes[1], width, _check_positive("thickness_m", thickness_m), quadrature_points)


def _columns(table, names: tuple[str, ...], what: str) -> list[np.ndarray]:
    out = []
    for name in names:
        try:
            col = table[name]
        except (KeyError, ValueError, IndexError):
            raise StressInputError(f"{what} lacks the column {name!r}: it needs {', '.join(names)}") from None
        out.append(np.asarray(col, dtype=np.float64).ravel())
    sizes = {c.size for c in out}
    if len(sizes) > 1:
        raise StressInputError(f"{what}: columns {', '.join(names)} differ in length ({sorted(sizes)})")
    return out


def _axis_kernel(centres: np.ndarray, nodes: np.ndarray, width_m: float, spacing_m: float) -> sp.csr_matrix:
    """Sparse (len(centres), len(nodes)) matrix of the 1D Gaussian g(centre - node), in 1/m.

    g is cut at 3w and normalised over [-3w, 3w]; its variance is w^2 - h^2/6 (h the node
    spacing) because the linear assignment to the nodes adds h^2/6: a point spreads by w^2.
    """
    reach = CUTOFF_WIDTHS * width_m
    sigma = math.sqrt(width_m**2 - spacing_m**2 / 6)
    norm = 1.0 / (math.sqrt(2 * math.pi) * sigma * math.erf(reach / (math.sqrt(2) * sigma)))
    k = math.ceil(2 * reach / spacing_m) + 1
    cols = np.minimum(np.searchsorted(nodes, centres - reach)[:, None] + np.arange(k), nodes.size - 1)
    u = centres[:, None] - nodes[cols]
    values = np.where(np.abs(u) <= reach, norm * np.exp(-0.5 * (u / sigma) ** 2), 0.0)
    rows = np.broadcast_to(np.arange(centres.size)[:, None], cols.shape)
    m = sp.csr_matrix((values.ravel(), (rows.ravel(), cols.ravel())), shape=(centres.size, nodes.size))
    m.sum_duplicates()
    m.eliminate_zeros()
    return m


@dataclass(frozen=True)
class _Mesh:
    """The deposit mesh of a grid: nodes spaced w / MESH_PER_WIDTH, reaching 3w past the grid."""

    x0: float
    z0: float
    h: float
    nx: int
    nz: int
    kx: sp.csr_matrix  # (grid nx, mesh nx)
    kz: sp.csr_matrix  # (grid nz, mesh nz)


def _mesh(grid: Grid) -> _Mesh:
    h = grid.width_m / MESH_PER_WIDTH
    pad = CUTOFF_WIDTHS * grid.width_m + h
    axes = []
    for centres in (grid.x_m, grid.z_m):
        lo = centres[0] - pad
        n = math.ceil((centres[-1] + pad - lo) / h) + 1
        axes.append((lo, n, _axis_kernel(centres, lo + h * np.arange(n), grid.width_m, h)))
    (x0, nx, kx), (z0, nz, kz) = axes
    return _Mesh(x0, z0, h, nx, nz, kx, kz)


def _assign(mesh: _Mesh, x: np.ndarray, z: np.ndarray) -> sp.csc_matrix:
    """Linear (cloud-in-cell) assignment of points to the mesh nodes: (mesh nz * nx, n); each
    column sums to 1, or to 0 for a point off the mesh (too far to reach the grid)."""
    fx, fz = (x - mesh.x0) / mesh.h, (z - mesh.z0) / mesh.h
    ix, iz = np.floor(fx).astype(np.int64), np.floor(fz).astype(np.int64)
    ax, az = fx - ix, fz - iz
    on = (ix >= 0) & (ix < mesh.nx - 1) & (iz >= 0) & (iz < mesh.nz - 1)
    ix, iz = np.where(on, ix, 0), np.where(on, iz, 0)
    node = iz * mesh.nx + ix
    rows = np.stack([node, node + 1, node + mesh.nx, node + mesh.nx + 1], axis=1)
    values = np.stack([(1 - az) * (1 - ax), (1 - az) * ax, az * (1 - ax), az * ax], axis=1) * on[:, None]
    # four nodes per point, column by column: built as CSC directly, with no sort
    return sp.csc_matrix((values.ravel(), rows.ravel(), np.arange(0, 4 * x.size + 1, 4)),
                         shape=(mesh.nz * mesh.nx, x.size))


def _spread(grid: Grid, x, z, weights: np.ndarray) -> np.ndarray:
    """sum_p weights[p, c] phi(r - r_p) / t on the grid: (c, nz, nx).

    The points are assigned to a fine mesh (linear weights keep each point's total and
    centroid), then the mesh is smoothed by the separable Gaussian at the grid's cell centres:
    two sparse products per frame instead of a kernel evaluation per point and cell.
    """
    nz, nx = grid.shape
    c = weights.shape[1]
    if x.size == 0:
        return np.zeros((c, nz, nx))
    mesh = _mesh(grid)
    on_mesh = np.asarray(_assign(mesh, x, z) @ weights).reshape(mesh.nz, mesh.nx, c)
    along_x = mesh.kx @ on_mesh.transpose(1, 0, 2).reshape(mesh.nx, mesh.nz * c)  # (nx, mesh nz * c)
    along_z = mesh.kz @ along_x.reshape(nx, mesh.nz, c).transpose(1, 0, 2).reshape(mesh.nz, nx * c)
    return np.asarray(along_z).reshape(nz, nx, c).transpose(2, 0, 1) / grid.thickness_m


def _branch_stress(grid: Grid, x, z, bx, bz, fx, fz) -> np.ndarray:
    """sum f (x) b int_0^1 phi(r - (x, z) + s b) ds / t over branches from (x, z) to (x, z) - b: (4, nz, nx)
    as xx, xz, zx, zz."""
    s, ws = np.polynomial.legendre.leggauss(grid.quadrature_points)
    s, ws = 0.5 * (s + 1), 0.5 * ws
    px = (x[None, :] - s[:, None] * bx[None, :]).ravel()
    pz = (z[None, :] - s[:, None] * bz[None, :]).ravel()
    dyad = np.stack([fx * bx, fx * bz, fz * bx, fz * bz], axis=1)  # (n, 4)
    weights = (ws[:, None, None] * dyad[None, :, :]).reshape(-1, 4)
    return _spread(grid, px, pz, weights)


def contact_stress(grid: Grid, pairs, walls=None) -> np.ndarray:
    """Contact stress (grain-grain and, with `walls`, the boundary term), compression positive:
    (4, nz, nx) in Pa, components xx, xz, zx, zz."""
    xi, zi, xj, zj, fx, fz = _columns(pairs, PAIR_COLUMNS, "pairs")
    x, z, bx, bz = xi, zi, xi - xj, zi - zj
    if walls is not None:
        wx, wz, cx, cz, wfx, wfz = _columns(walls, WALL_COLUMNS, "walls")
        x, z, bx, bz = np.concatenate([x, wx]), np.concatenate([z, wz]), np.concatenate([bx, wx - cx]), \
            np.concatenate([bz, wz - cz])
        fx, fz = np.concatenate([fx, wfx]), np.concatenate([fz, wfz])
    return _branch_stress(grid, x, z, bx, bz, fx, fz)


def mass_fields(grid: Grid, grains) -> dict[str, np.ndarray]:
    """Density (kg/m^3), momentum (kg/(m^2 s)), velocity (m/s; NaN where no grain reaches) and
    kinetic stress (Pa, xx, xz, zz) on the grid, each (nz, nx)."""
    x, z, vx, vz, m = _columns(grains, GRAIN_COLUMNS, "grains")
    rho, px, pz, mxx, mxz, mzz = _spread(
        grid, x, z, np.stack([m, m * vx, m * vz, m * vx * vx, m * vx * vz, m * vz * vz], axis=1))
    with np.errstate(invalid="ignore", divide="ignore"):
        ux = np.where(rho > 0, px / rho, np.nan)
        uz = np.where(rho > 0, pz / rho, np.nan)
    # sum m v'v' phi = sum m v v phi - rho V V, since sum m v phi = rho V
    reached = rho > 0
    kxx = np.where(reached, mxx - px * np.nan_to_num(ux), 0.0)
    kxz = np.where(reached, mxz - px * np.nan_to_num(uz), 0.0)
    kzz = np.where(reached, mzz - pz * np.nan_to_num(uz), 0.0)
    return {"density_kg_m3": rho, "momentum_x": px, "momentum_z": pz, "velocity_x": ux, "velocity_z": uz,
            "kinetic_xx": kxx, "kinetic_xz": kxz, "kinetic_zz": kzz}


def coarse_grain_frame(grid: Grid, grains, pairs, walls=None) -> dict[str, np.ndarray]:
    """Every field of FIELDS for one frame, each (nz, nx); sigma_* are the total stress
    (contact + boundary + kinetic), Pa, compression positive."""
    out = mass_fields(grid, grains)
    c = contact_stress(grid, pairs, walls)
    out["sigma_xx"] = c[0] + out["kinetic_xx"]
    out["sigma_xz"] = c[1] + out["kinetic_xz"]
    out["sigma_zx"] = c[2] + out["kinetic_xz"]
    out["sigma_zz"] = c[3] + out["kinetic_zz"]
    return out


def coarse_grain_frames(grid: Grid, frames: Iterable[tuple]) -> dict[str, np.ndarray]:
    """The fields of a sequence of frames, each frame (grains, pairs) or (grains, pairs, walls):
    every field stacked to (frames, nz, nx)."""
    per_frame = [coarse_grain_frame(grid, *frame) for frame in frames]
    if not per_frame:
        raise StressInputError("frames is empty: at least one frame is needed")
    return {name: np.stack([f[name] for f in per_frame]) for name in FIELDS}


def principal_stresses(sigma_xx, sigma_zz, sigma_xz) -> tuple[np.ndarray, np.ndarray]:
    """In-plane principal stresses s1 >= s2 (Pa) of a symmetric 2D stress, any array shape."""
    sxx, szz, sxz = (np.asarray(a, dtype=np.float64) for a in (sigma_xx, sigma_zz, sigma_xz))
    centre = 0.5 * (sxx + szz)
    radius = np.hypot(0.5 * (sxx - szz), sxz)
    return centre + radius, centre - radius


def mobilised_friction_deg(sigma_xx, sigma_zz, sigma_xz, density_kg_m3=None,
                           min_density_kg_m3: float = 0.0) -> np.ndarray:
    """phi_mob in degrees, from sin(phi_mob) = (s1 - s2) / (s1 + s2), any array shape.

    NaN where s1 + s2 <= 0 (no mean compression) or, with `density_kg_m3`, where the density is
    below `min_density_kg_m3` (cells at the edge of the pile). A state with s2 < 0 (tension
    across one direction, which a cohesionless packing cannot bear) gives 90 degrees.
    Pass the symmetric part (sigma_xz + sigma_zx) / 2 as sigma_xz.
    """
    s1, s2 = principal_stresses(sigma_xx, sigma_zz, sigma_xz)
    total = s1 + s2
    valid = total > 0
    if density_kg_m3 is not None:
        if not (math.isfinite(min_density_kg_m3) and min_density_kg_m3 >= 0):
            raise StressInputError(f"min_density_kg_m3 = {min_density_kg_m3!r}: must be a finite number >= 0")
        density = np.asarray(density_kg_m3, dtype=np.float64)
        if density.shape != total.shape:
            raise StressInputError(f"density_kg_m3 has shape {density.shape}: must match the stress, {total.shape}")
        valid &= density >= min_density_kg_m3
    with np.errstate(invalid="ignore", divide="ignore"):
        sin_phi = np.clip((s1 - s2) / total, 0.0, 1.0)
    return np.where(valid, np.degrees(np.arcsin(sin_phi)), np.nan)


def failure_region(phi_mob_deg, phi_deg: float) -> np.ndarray:
    """Boolean mask of the cells where phi_mob reaches phi (degrees); NaN cells are outside."""
    if not (math.isfinite(phi_deg) and 0 < phi_deg < 90):
        raise StressInputError(f"phi_deg = {phi_deg!r}: must be an angle in degrees within (0, 90)")
    phi_mob = np.asarray(phi_mob_deg, dtype=np.float64)
    return np.greater_equal(phi_mob, phi_deg, where=np.isfinite(phi_mob), out=np.zeros(phi_mob.shape, bool))


def failure_plane_angle_deg(x_m, z_m, failure, wall_x_m: float, reach_m: float,
                            min_columns: int = 3) -> float | None:
    """The angle (deg, from the horizontal) of the plane through the wall's foot that best fits
    the lower boundary of the failure region `failure` (nz, nx booleans on cell centres x_m, z_m,
    z rising): in each column within `reach_m` of the wall's face, the run of failure cells that
    starts at the column's highest one ends at the boundary (cells at failure deeper down, cut
    off from that run, are not the wedge's); the plane z = (x - wall_x) tan(alpha) is fitted to
    those boundary points by least squares. None when fewer than `min_columns` columns hold
    failure cells."""
    x_m, z_m, failure = np.asarray(x_m, float), np.asarray(z_m, float), np.asarray(failure, bool)
    if failure.shape != (z_m.size, x_m.size):
        raise StressInputError(f"failure has shape {failure.shape}: must be (nz, nx) = "
                               f"({z_m.size}, {x_m.size})")
    dx = x_m - wall_x_m
    columns = np.flatnonzero((dx > 0) & (dx <= reach_m) & failure.any(axis=0))
    if columns.size < min_columns:
        return None
    nz = z_m.size
    from_top = failure[::-1, columns]                  # row 0 is the highest cell
    top = np.argmax(from_top, axis=0)                  # the highest failure cell
    below = np.arange(nz)[:, None] >= top[None, :]
    ended = below & ~from_top                          # the first non-failure cell under it ends the run
    bottom = np.where(ended.any(axis=0), np.argmax(ended, axis=0) - 1, nz - 1)
    lowest = z_m[nz - 1 - bottom]
    d = dx[columns]
    return float(np.degrees(np.arctan2(np.dot(d, lowest), np.dot(d, d))))
