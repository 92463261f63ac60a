"""Coarse-grained stress and mobilised friction: synthetic contact networks with known answers,
and a real tiny LIGGGHTS run (overburden, symmetry at rest)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.constants import g as GRAVITY

from analysis.physics.stress import (
    FIELDS,
    Grid,
    StressInputError,
    coarse_grain_frame,
    coarse_grain_frames,
    contact_stress,
    failure_region,
    make_grid,
    mass_fields,
    mobilised_friction_deg,
    principal_stresses,
)

D = 0.004  # grain diameter (m)
T = 0.004  # layer thickness (m)


def _plane_integral(grid: Grid, field: np.ndarray) -> np.ndarray:
    dx, dz = grid.cell_m
    return field.sum(axis=(-2, -1)) * dx * dz


def test_single_contact_integrates_to_the_virial_of_its_force():
    grid = make_grid((0, 0.05), (0, 0.05), diameter_m=D, cell_diameters=0.25, width_diameters=1.0, thickness_m=T)
    ri, rj = np.array([0.0231, 0.0249]), np.array([0.0262, 0.0273])
    f = np.array([-0.31, 0.07])  # force on i from j, not along the branch: a tangential part too
    pairs = {"x_i": [ri[0]], "z_i": [ri[1]], "x_j": [rj[0]], "z_j": [rj[1]], "fx": [f[0]], "fz": [f[1]]}
    sigma = contact_stress(grid, pairs)
    virial = np.outer(f, ri - rj).ravel()  # xx, xz, zx, zz
    # within the error of summing the cut kernel over cells of w/4
    np.testing.assert_allclose(_plane_integral(grid, sigma) * T, virial, rtol=3e-3)


def test_one_grain_spreads_as_the_gaussian_kernel():
    w = 1.0 * D
    grid = make_grid((0, 0.04), (0, 0.04), diameter_m=D, cell_diameters=0.25, width_diameters=1.0, thickness_m=T)
    x0, z0, m = 0.0193, 0.0211, 2e-4
    rho = mass_fields(grid, {"x": [x0], "z": [z0], "vx": [0.0], "vz": [0.0], "mass": [m]})["density_kg_m3"]
    def g(u):
        return np.where(np.abs(u) <= 3 * w, np.exp(-0.5 * (u / w) ** 2), 0) / (math.sqrt(2 * math.pi) * w * math.erf(3 / math.sqrt(2)))
    expected = m * g(grid.z_m - z0)[:, None] * g(grid.x_m - x0)[None, :] / T
    # the mesh smooths the step of the cut at 3w (1.1% of the peak): within 2% of the peak
    assert np.abs(rho - expected).max() < 0.02 * expected.max()


def test_wall_contact_integrates_to_force_times_branch_from_the_contact_point():
    grid = make_grid((0, 0.04), (0, 0.04), diameter_m=D, cell_diameters=0.25, width_diameters=1.0, thickness_m=T)
    r, c = np.array([0.0170, 0.0200]), np.array([0.0150, 0.0201])
    f = np.array([0.8, 0.1])
    walls = {"x": [r[0]], "z": [r[1]], "cx": [c[0]], "cz": [c[1]], "fx": [f[0]], "fz": [f[1]]}
    empty = {k: [] for k in ("x_i", "z_i", "x_j", "z_j", "fx", "fz")}
    sigma = contact_stress(grid, empty, walls)
    np.testing.assert_allclose(_plane_integral(grid, sigma) * T, np.outer(f, r - c).ravel(), rtol=3e-3)
    assert sigma[0].max() > 0  # a wall pushing a grain compresses it along x


def _triangular_lattice(spacing_m: float, nx: int, nz: int):
    i, k = np.meshgrid(np.arange(nx), np.arange(nz))
    x = (i + 0.5 * (k % 2)) * spacing_m
    z = k * spacing_m * math.sqrt(3) / 2
    pos = np.column_stack([x.ravel(), z.ravel()])
    # every pair at one spacing: the lattice's contacts, each once
    d = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=2)
    a, b = np.nonzero(np.triu(np.isclose(d, spacing_m, rtol=1e-6), 1))
    return pos, a, b


def test_uniform_compressed_triangular_lattice_gives_the_applied_stress():
    a_m, force_n, mass_kg = D, 0.05, 1e-4
    pos, i, j = _triangular_lattice(a_m, 30, 30)
    unit = (pos[i] - pos[j]) / a_m
    f = force_n * unit  # repulsive: on i, away from j
    pairs = {"x_i": pos[i, 0], "z_i": pos[i, 1], "x_j": pos[j, 0], "z_j": pos[j, 1], "fx": f[:, 0], "fz": f[:, 1]}
    n = len(pos)
    grains = {"x": pos[:, 0], "z": pos[:, 1], "vx": np.zeros(n), "vz": np.zeros(n), "mass": np.full(n, mass_kg)}
    grid = make_grid((0, 30 * a_m), (0, 26 * a_m), diameter_m=D, cell_diameters=0.5, width_diameters=1.0,
                     thickness_m=T)
    out = coarse_grain_frame(grid, grains, pairs)
    # three contacts per grain, each f a n (x) n, over the area sqrt(3)/2 a^2 of a grain: sqrt(3) F / (a t)
    applied = math.sqrt(3) * force_n / (a_m * T)
    inner = ((grid.x_m > 8 * a_m) & (grid.x_m < 22 * a_m))[None, :] & \
            ((grid.z_m > 7 * a_m) & (grid.z_m < 19 * a_m))[:, None]
    np.testing.assert_allclose(out["sigma_xx"][inner], applied, rtol=0.02)
    np.testing.assert_allclose(out["sigma_zz"][inner], applied, rtol=0.02)
    assert np.abs(out["sigma_xz"][inner]).max() < 0.01 * applied
    density = mass_kg / (math.sqrt(3) / 2 * a_m**2 * T)
    np.testing.assert_allclose(out["density_kg_m3"][inner], density, rtol=0.02)


def test_kinetic_stress_is_the_velocity_fluctuation_about_the_local_mean():
    a_m, mass_kg, mean_v, jitter = D, 1e-4, 0.3, 0.02
    pos, _, _ = _triangular_lattice(a_m, 30, 30)
    n = len(pos)
    sign = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
    grains = {"x": pos[:, 0], "z": pos[:, 1], "vx": mean_v + jitter * sign, "vz": np.zeros(n),
              "mass": np.full(n, mass_kg)}
    grid = make_grid((0, 30 * a_m), (0, 26 * a_m), diameter_m=D, cell_diameters=0.5, width_diameters=1.5,
                     thickness_m=T)
    out = mass_fields(grid, grains)
    inner = ((grid.x_m > 8 * a_m) & (grid.x_m < 22 * a_m))[None, :] & \
            ((grid.z_m > 7 * a_m) & (grid.z_m < 19 * a_m))[:, None]
    rho = out["density_kg_m3"][inner]
    np.testing.assert_allclose(out["velocity_x"][inner], mean_v, rtol=0.01)
    # the uniform drift mean_v carries no stress; the +-jitter does: rho jitter^2
    np.testing.assert_allclose(out["kinetic_xx"][inner], rho * jitter**2, rtol=0.05)
    assert np.abs(out["kinetic_zz"][inner]).max() < 1e-9 * (rho * jitter**2).max()


def test_stack_of_frames_has_frames_nz_nx_fields_equal_to_single_frames():
    grid = make_grid((0, 0.03), (0, 0.02), diameter_m=D, cell_diameters=0.5, width_diameters=1.0, thickness_m=T)
    rng = np.random.default_rng(5)
    frames = []
    for _ in range(3):
        n, m = 40, 60
        grains = {"x": rng.uniform(0, 0.03, n), "z": rng.uniform(0, 0.02, n), "vx": rng.normal(size=n),
                  "vz": rng.normal(size=n), "mass": np.full(n, 1e-4)}
        pairs = {k: rng.uniform(0, 0.02, m) for k in ("x_i", "z_i", "x_j", "z_j", "fx", "fz")}
        frames.append((grains, pairs))
    stack = coarse_grain_frames(grid, frames)
    assert set(stack) == set(FIELDS)
    assert stack["sigma_zz"].shape == (3, *grid.shape)
    single = coarse_grain_frame(grid, *frames[1])
    np.testing.assert_allclose(stack["sigma_xz"][1], single["sigma_xz"])


def test_mobilised_friction_of_a_known_stress_state():
    # sxx = 2 szz, no shear: s1 = 2 szz, s2 = szz, sin(phi) = 1/3
    phi = mobilised_friction_deg(2000.0, 1000.0, 0.0)
    assert phi == pytest.approx(math.degrees(math.asin(1 / 3)), abs=1e-9)
    # the same state seen in axes turned by 30 degrees: the same angle
    c, s = math.cos(math.radians(30)), math.sin(math.radians(30))
    rot = np.array([[c, -s], [s, c]])
    sig = rot @ np.diag([2000.0, 1000.0]) @ rot.T
    assert mobilised_friction_deg(sig[0, 0], sig[1, 1], sig[0, 1]) == pytest.approx(phi, abs=1e-9)
    s1, s2 = principal_stresses(sig[0, 0], sig[1, 1], sig[0, 1])
    assert (s1, s2) == (pytest.approx(2000.0), pytest.approx(1000.0))


def test_mobilised_friction_is_nan_without_compression_or_grains_and_90_in_tension():
    sxx = np.array([-1.0, 100.0, 100.0, 100.0])
    szz = np.array([-1.0, 100.0, -50.0, 100.0])
    density = np.array([500.0, 500.0, 500.0, 1.0])
    phi = mobilised_friction_deg(sxx, szz, np.zeros(4), density, min_density_kg_m3=100.0)
    assert np.isnan(phi[0]) and np.isnan(phi[3])
    assert phi[1] == pytest.approx(0.0)
    assert phi[2] == pytest.approx(90.0)


def test_failure_region_marks_cells_at_or_beyond_phi_and_not_nan():
    phi_mob = np.array([[10.0, 30.0], [np.nan, 31.0]])
    np.testing.assert_array_equal(failure_region(phi_mob, 30.0), [[False, True], [False, True]])


@pytest.mark.parametrize("kwargs, word", [
    ({"cell_diameters": 0.0}, "cell_diameters"),
    ({"width_diameters": -1.0}, "width_diameters"),
    ({"thickness_m": float("nan")}, "thickness_m"),
])
def test_bad_grid_arguments_are_named(kwargs, word):
    args = {"diameter_m": D, "cell_diameters": 0.5, "width_diameters": 1.0, "thickness_m": T, **kwargs}
    with pytest.raises(StressInputError, match=word):
        make_grid((0, 0.03), (0, 0.02), **args)


def test_missing_column_is_named():
    grid = make_grid((0, 0.03), (0, 0.02), diameter_m=D, cell_diameters=0.5, width_diameters=1.0, thickness_m=T)
    with pytest.raises(StressInputError, match="'fz'"):
        contact_stress(grid, {"x_i": [0.01], "z_i": [0.01], "x_j": [0.012], "z_j": [0.01], "fx": [1.0]})


# ---------------------------------------------------------------- a real run
@pytest.fixture(scope="module")
def settled_frame(contact_run):
    """Grains and contacts of frame 0 (the settled pile, the wall at rest) of the shared run
    with contacts (conftest's CONTACT_PILE)."""
    import json

    from analysis.io.contacts import read_contact_dump
    from analysis.io.dumps import iter_frames
    from liggghts_driver.derived import derive
    from liggghts_driver.scene import scene_from_dict

    scene = scene_from_dict(json.loads((contact_run / "scene.json").read_text()))
    d = derive(scene)
    frame = next(iter_frames(contact_run / "strobe.dump"))
    r = frame.columns["radius"]
    grains = {"x": frame.columns["x"], "z": frame.columns["z"], "vx": frame.columns["vx"], "vz": frame.columns["vz"],
              "mass": scene.grains.density_kg_m3 * math.pi * r**2 * d.thickness_m}
    pairs = read_contact_dump(contact_run / "contacts.dump", "pair")[frame.step]
    walls = read_contact_dump(contact_run / "wall_contacts.dump", "wall")[frame.step]
    return scene, d, grains, pairs, walls


@pytest.mark.liggghts
@pytest.mark.slow
def test_vertical_stress_of_a_settled_pile_is_its_overburden(settled_frame):
    scene, d, grains, pairs, walls = settled_frame
    D_m = scene.grains.diameter_m
    grid = make_grid((0, scene.geometry.length_m), (0, scene.geometry.height_m), diameter_m=D_m,
                     cell_diameters=0.5, width_diameters=1.0, thickness_m=d.thickness_m)
    out = coarse_grain_frame(grid, grains, pairs, walls)
    surface = np.percentile(grains["z"] + 0.5 * D_m, 95)  # top of the grains, flat after the trim
    far = (grid.x_m > 0.3 * scene.geometry.length_m) & (grid.x_m < 0.7 * scene.geometry.length_m)
    interior = (grid.z_m > 4 * D_m) & (grid.z_m < surface - 4 * D_m)
    rho_bulk = out["density_kg_m3"][np.ix_(interior, far)].mean()
    depth = surface - grid.z_m[interior]
    measured = out["sigma_zz"][np.ix_(interior, far)].mean(axis=1)
    expected = rho_bulk * GRAVITY * depth
    assert rho_bulk == pytest.approx(0.8 * scene.grains.density_kg_m3, rel=0.15)  # a random packing of disks
    np.testing.assert_allclose(measured, expected, rtol=0.15)


@pytest.mark.liggghts
@pytest.mark.slow
def test_stress_of_a_pile_at_rest_is_symmetric(settled_frame):
    scene, d, grains, pairs, walls = settled_frame
    grid = make_grid((0, scene.geometry.length_m), (0, scene.geometry.height_m), diameter_m=scene.grains.diameter_m,
                     cell_diameters=0.5, width_diameters=1.0, thickness_m=d.thickness_m)
    out = coarse_grain_frame(grid, grains, pairs, walls)
    inside = out["density_kg_m3"] > 0.5 * np.nanmax(out["density_kg_m3"])
    scale = np.abs(out["sigma_zz"][inside]).mean()
    asym = np.abs(out["sigma_xz"] - out["sigma_zx"])[inside]
    shear = np.abs(out["sigma_xz"] + out["sigma_zx"])[inside] / 2
    assert asym.mean() < 0.05 * scale
    assert shear.mean() > asym.mean()  # the check is not empty: the shear itself is resolved


def test_failure_plane_angle_recovers_a_prescribed_plane():
    from analysis.physics.stress import failure_plane_angle_deg

    x = np.linspace(-0.01, 0.2, 85)
    z = np.linspace(0.0, 0.1, 41)
    for alpha in (20.0, 35.0, 50.0):
        wedge = z[:, None] >= (x[None, :] - 0.0) * np.tan(np.radians(alpha))
        got = failure_plane_angle_deg(x, z, wedge, 0.0, reach_m=0.1)
        # the lowest cell at failure lies within one cell above the plane
        assert got == pytest.approx(alpha, abs=2.0)
    assert failure_plane_angle_deg(x, z, np.zeros((41, 85), bool), 0.0, 0.1) is None
    with pytest.raises(ValueError, match="must be"):
        failure_plane_angle_deg(x, z, np.zeros((3, 3), bool), 0.0, 0.1)


def test_failure_plane_angle_ignores_failure_cells_cut_off_below_the_wedge():
    from analysis.physics.stress import failure_plane_angle_deg

    x = np.linspace(-0.01, 0.2, 85)
    z = np.linspace(0.0, 0.1, 41)
    wedge = z[:, None] >= x[None, :] * np.tan(np.radians(35.0))
    wedge[:3, ::4] = True  # scattered cells at failure near the floor, under the wedge
    assert failure_plane_angle_deg(x, z, wedge, 0.0, reach_m=0.1) == pytest.approx(35.0, abs=2.0)
