"""The stress stage of a run's analysis: coarse-grained stress, mobilised friction and the failure
region at every frame that has contacts, and the checks of consistency of that stress.

`stress_maps(run, ...)` takes a loaded `Run` whose file holds /contacts (a run with
`output.contacts = true`); `analysis.compute.compute` calls it and stores the result under
/analysis/stress. Fields are (frames, nz, nx) on cell centres x, z (m); stress in Pa,
compression positive; angles in degrees. docs/analysis.md describes every field.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import h5py
import numpy as np
import pandas as pd

from .errors import AnalysisError
from .io.contacts import read_contacts_h5
from .io.h5md import Run
from .physics.stress import StressInputError, coarse_grain_frame, failure_region, make_grid, mobilised_friction_deg
from .physics.stress_checks import asymmetry, overburden_profile, wall_force_check

# Cells of half a diameter sample a kernel one diameter wide (standard deviation) at two
# points per width: finer cells cost time and show no more, a wider kernel blurs the failure
# plane, a narrower one leaves the grain-scale force network in the field (Weinhart et al.
# 2012 find the fields nearly independent of w between about 0.5 and 1 D in the bulk).
CELL_DIAMETERS = 0.5
WIDTH_DIAMETERS = 1.0
MIN_DENSITY_FRACTION = 0.5  # phi_mob only where the density is at least this part of the bulk density
EDGE_WIDTHS = 3.0  # the overburden region keeps this many kernel widths + a diameter off every boundary


@dataclass
class StressMaps:
    """Coarse-grained fields of the frames with contacts, and their checks; SI units.

    x, z: cell centres (m). frames: indices of the frames (into Run.step) the fields are of;
    step: their steps. cell_m, width_m: cell size and kernel width (standard deviation), m;
    thickness_m: the layer thickness the fields are per volume of.
    density (kg/m^3), sigma_xx, sigma_zz, sigma_xz (the symmetric part (xz + zx) / 2),
    asymmetry (sigma_xz - sigma_zx as computed), pressure ((xx + zz) / 2), deviator
    ((s1 - s2) / 2, the largest shear stress), all Pa: (F, nz, nx).
    phi_mob: mobilised friction (deg), NaN where the density is below min_density_kg_m3.
    phi_deg: the bulk friction angle of the failure region (None when the scene gives none);
    failure: phi_mob >= phi_deg (F, nz, nx), None without phi_deg.
    wall_fx_N: (F,) sum of the bulldozer contacts' fx (force on the grains).
    wall_force: `wall_force_check` table (None without a force series).
    overburden: `overburden_profile` of frame 0 (None if frame 0 has no contacts).
    asymmetry_rest: `asymmetry` at frame 0 over the cells dense enough for phi_mob.
    chains: contact segments of the frames drawn as force chains, {frame index: DataFrame
    with x_i, z_i, x_j, z_j, fn_N (normal force magnitude)}.
    """

    x: np.ndarray
    z: np.ndarray
    frames: np.ndarray
    step: np.ndarray
    cell_m: float
    width_m: float
    thickness_m: float
    min_density_kg_m3: float
    density: np.ndarray
    sigma_xx: np.ndarray
    sigma_zz: np.ndarray
    sigma_xz: np.ndarray
    asymmetry: np.ndarray
    pressure: np.ndarray
    deviator: np.ndarray
    phi_mob: np.ndarray
    phi_deg: float | None
    failure: np.ndarray | None
    wall_fx_N: np.ndarray
    wall_force: pd.DataFrame | None
    overburden: pd.DataFrame | None
    asymmetry_rest: float | None
    chains: dict


def chain_segments(pairs: pd.DataFrame) -> pd.DataFrame:
    """Force-chain segments of a pair contact table: the grain centres x_i, z_i, x_j, z_j (m) and
    the normal force magnitude fn_N (N)."""
    fn = np.sqrt(pairs["fnx"] ** 2 + pairs["fny"] ** 2 + pairs["fnz"] ** 2)
    return pd.DataFrame({"x_i": pairs["x_i"], "z_i": pairs["z_i"], "x_j": pairs["x_j"],
                         "z_j": pairs["z_j"], "fn_N": fn})


def stress_maps(run: Run, *, diameter_m: float, thickness_m: float, grain_density_kg_m3: float | None,
                bulk_density_kg_m3: float | None, wall_x: np.ndarray, surface_x: np.ndarray,
                surface_h0: np.ndarray, far_wall_x_m: float | None, phi_deg: float | None,
                chain_frames=(), cell_diameters: float = CELL_DIAMETERS,
                width_diameters: float = WIDTH_DIAMETERS) -> StressMaps:
    """The stress fields of every frame of `run` that has contacts; see `StressMaps`.

    wall_x: the wall face per frame (m); surface_x, surface_h0: the free surface at frame 0 (m);
    far_wall_x_m: the far wall (None: the far end of the grains). Grain masses are the file's
    `mass` element, else grain_density_kg_m3 x pi r^2 x thickness_m (as the decks set them).
    chain_frames: frame indices whose contacts are kept as force-chain segments.
    """
    steps = run.contact_steps
    with_contacts = np.flatnonzero(np.isin(run.step, steps["pair"]))
    if not len(with_contacts):
        raise AnalysisError(f"{run.path}: no frame has contacts")
    if "mass" not in run.elements and grain_density_kg_m3 is None:
        raise AnalysisError(f"{run.path}: the grains' mass is unknown (no `mass` in the dump, no "
                            "grains.density_kg_m3 in the scene)")
    positions = run.positions
    radius = run.elements.get("radius")
    r_all = np.asarray(radius if radius is not None else np.broadcast_to(run.radius, positions.shape[:2]))
    reach = positions[..., [0, 2]]
    lo = np.nanmin(reach - r_all[..., None], axis=(0, 1))
    hi = np.nanmax(reach + r_all[..., None], axis=(0, 1))
    try:
        grid = make_grid((float(lo[0]), float(hi[0])), (0.0, float(hi[1])), diameter_m=diameter_m,
                         cell_diameters=cell_diameters, width_diameters=width_diameters, thickness_m=thickness_m)
    except StressInputError as exc:
        raise AnalysisError(str(exc), option="stress cell and width") from None

    fields = {name: [] for name in ("density_kg_m3", "sigma_xx", "sigma_zz", "sigma_xz", "sigma_zx")}
    wall_fx, chains = [], {}
    with h5py.File(run.path, "r") as f:
        has_wall = {int(s) for s in steps["wall"]}
        for k in with_contacts:
            s = int(run.step[k])
            ok = np.isfinite(positions[k]).all(axis=1)
            r = r_all[k][ok]
            v = run.velocities[k][ok] if run.velocities is not None else np.zeros((ok.sum(), 3))
            mass = run.elements["mass"][k][ok] if "mass" in run.elements else \
                grain_density_kg_m3 * math.pi * r**2 * thickness_m
            grains = {"x": positions[k][ok, 0], "z": positions[k][ok, 2], "vx": v[:, 0], "vz": v[:, 2], "mass": mass}
            pairs = read_contacts_h5(f, "pair", [s])[s]
            walls = read_contacts_h5(f, "wall", [s])[s] if s in has_wall else None
            out = coarse_grain_frame(grid, grains, pairs, walls)
            for name, stack in fields.items():
                stack.append(out[name])
            wall_fx.append(float(walls["fx"].sum()) if walls is not None else np.nan)
            if k in chain_frames:
                chains[int(k)] = chain_segments(pairs)
    rho, sxx, szz = (np.stack(fields[n]) for n in ("density_kg_m3", "sigma_xx", "sigma_zz"))
    sxz_raw, szx = np.stack(fields["sigma_xz"]), np.stack(fields["sigma_zx"])
    sxz = 0.5 * (sxz_raw + szx)
    min_density = MIN_DENSITY_FRACTION * (bulk_density_kg_m3 if bulk_density_kg_m3 else float(np.nanmax(rho[0])))
    phi_mob = mobilised_friction_deg(sxx, szz, sxz, rho, min_density)
    deviator = np.hypot(0.5 * (sxx - szz), sxz)

    series = run.force
    wall_force = wall_force_check(run.step[with_contacts], wall_fx, series) \
        if "P_N" in series and len(series) else None
    overburden = asym = None
    if with_contacts[0] == 0:
        d = diameter_m
        near, far = float(wall_x[0]), far_wall_x_m if far_wall_x_m is not None else float(hi[0])
        h0 = float(np.nanmedian(surface_h0))
        margin = EDGE_WIDTHS * grid.width_m + d
        x_range = (near + max(h0, margin), far - max(h0, margin))
        if x_range[1] - x_range[0] < 4 * d:  # a short pile: its middle third
            x_range = (near + (far - near) / 3, far - (far - near) / 3)
        overburden = overburden_profile(grid.x_m, grid.z_m, szz[0], rho[0], surface_x, surface_h0,
                                        x_range_m=x_range, margin_m=margin, bulk_density_kg_m3=bulk_density_kg_m3)
        asym = asymmetry(sxz_raw[0], szx[0], szz[0], rho[0] >= min_density)
    return StressMaps(
        x=grid.x_m, z=grid.z_m, frames=with_contacts, step=run.step[with_contacts], cell_m=grid.cell_m[0],
        width_m=grid.width_m, thickness_m=thickness_m, min_density_kg_m3=min_density, density=rho,
        sigma_xx=sxx, sigma_zz=szz, sigma_xz=sxz, asymmetry=sxz_raw - szx, pressure=0.5 * (sxx + szz),
        deviator=deviator, phi_mob=phi_mob, phi_deg=phi_deg,
        failure=failure_region(phi_mob, phi_deg) if phi_deg is not None else None,
        wall_fx_N=np.asarray(wall_fx), wall_force=wall_force, overburden=overburden, asymmetry_rest=asym,
        chains=chains)
