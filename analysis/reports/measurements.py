"""The paper's observables measured on a study's runs: per run at steady state, then per setting
(an ensemble of seeds) with standard errors, and the scaling laws the paper leaves open.

A run's cycles are split into a transient and a steady window (`analysis.physics.transient.steady_window`:
the last half of its cycles, at least 3): slope and force are averaged over the steady
window; the mean flow, the diffusion coefficients and the failure angles are measured on its
frames alone. The first cycle of a run started flat gives the macroscopic angles
(`analysis.physics.calibration`). Units SI; speeds in m per cycle, D in m^2 per cycle.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pandas as pd
from scipy import stats

from analysis.physics import calibration, coulomb
from analysis.physics.convection import cycle_displacements, flowing_cells, mean_speed
from analysis.physics.fluxes import boundary_fluxes
from analysis.io.h5md import Run, load
from analysis.compute import LAYER_DIAMETERS, compute
from analysis.physics.transient import slope_per_cycle, steady_window

REGIONS = ("wall", "surface", "bulk")


def from_cycle(run: Run, first_cycle: int) -> Run:
    """The run's frames from the start of cycle `first_cycle` on (phase 0), force series too."""
    i = first_cycle * run.frames_per_cycle
    force = run.force[run.force["step"] >= run.step[i]].reset_index(drop=True)
    return dataclasses.replace(
        run, step=run.step[i:], time=run.time[i:], positions=run.positions[i:],
        velocities=None if run.velocities is None else run.velocities[i:], box=run.box[i:],
        force=force, elements={name: v[i:] for name, v in run.elements.items()})


def cell_speed(field) -> np.ndarray:
    """Speed of the mean flow per cell (nx, nz), m per cycle, with the noise bias removed:
    sqrt(u^2 + w^2 - se_u^2 - se_w^2), 0 where the noise explains it all, NaN in empty cells.
    (|mean displacement| of a cell without any flow is about its standard error, which would
    otherwise set a floor under every speed.)"""
    se2 = np.nan_to_num(field.stderr_u) ** 2 + np.nan_to_num(field.stderr_w) ** 2
    return np.sqrt(np.clip(field.u**2 + field.w**2 - se2, 0.0, None))


def roll_diffusion(field, D: pd.DataFrame, diameter_m: float) -> dict:
    """Diffusion inside the flow only: D of the grains whose mean position lies in a flowing cell
    (`analysis.physics.convection.flowing_cells`), the mean noise-corrected speed of those cells,
    the share of the filled cells that flow, and the Peclet number speed x d / D_xx of the flow
    (NaN when no cell flows or no grain sits in one)."""
    moving = flowing_cells(field)
    v = float(np.mean(cell_speed(field)[moving])) if moving.any() else float("nan")
    out = {"speed_flowing": v, "flowing_cell_share": float(moving.sum() / max(np.isfinite(field.u).sum(), 1))}
    if "flowing" in D.index:
        f = D.loc["flowing"]
        out.update({f"{k}_flowing": float(f[k]) for k in ("D_xx", "D_xx_err", "D_zz", "D_zz_err")})
        out["peclet_flowing"] = v * diameter_m / out["D_xx_flowing"] if out["D_xx_flowing"] > 0 else float("nan")
    if "static" in D.index:
        out["D_xx_static"] = float(D.loc["static", "D_xx"])
    return out


def roll_fluxes(psi) -> tuple[float, float]:
    """(roll, counter): the largest and minus the smallest stream function, m^2 per cycle: the
    flux carried per cycle by the roll turning the paper's way (psi > 0: up the shear band,
    back down the free surface and the wall) and by one turning the other way."""
    if not np.isfinite(psi).any():
        return np.nan, np.nan
    return float(max(np.nanmax(psi), 0.0)), float(max(-np.nanmin(psi), 0.0))


def flow_by_region(field, surface_x_m, surface_h_m, layer_m) -> dict:
    """Mean flow per region of the pile, from a mean displacement field (`convection.MeanField`).

    Cells are "wall" within `layer_m` of x = 0, else "surface" within `layer_m` below the free
    surface h(x), else "bulk". Returns, per region, the mean speed |u| over its cells with data
    (`speed_<region>`, m/cycle, `cell_speed`) and the share of the summed speed
    (`share_<region>`), plus
    `w_wall` (mean vertical displacement in the wall layer: < 0 when grains go down along the
    wall) and `u_surface` (mean horizontal displacement in the surface layer: < 0 toward the
    wall, i.e. down the slope), and `drift_u` (mean u over all cells: 0 for a steady flow
    between the fixed walls, so a drift of the pile such as compaction)."""
    x, z = np.meshgrid(field.x, field.z, indexing="ij")
    h = np.interp(x, surface_x_m, np.where(np.isfinite(surface_h_m), surface_h_m, np.nan))
    label = np.where(x < layer_m, "wall", np.where(h - z < layer_m, "surface", "bulk"))
    speed = cell_speed(field)
    ok = np.isfinite(speed)
    total = speed[ok].sum()
    out = {}
    for region in REGIONS:
        cells = ok & (label == region)
        out[f"speed_{region}"] = float(speed[cells].mean()) if cells.any() else np.nan
        out[f"share_{region}"] = float(speed[cells].sum() / total) if total > 0 else np.nan
    # a steady flow between fixed walls carries no net horizontal flux through any section: a
    # mean u over the pile is a drift (compaction or creep), not part of a roll
    out["drift_u"] = float(np.nanmean(field.u))
    wall = ok & (label == "wall")
    surface = ok & (label == "surface")
    out["w_wall"] = float(field.w[wall].mean()) if wall.any() else np.nan
    out["u_surface"] = float(field.u[surface].mean()) if surface.any() else np.nan
    return out


def steady_boundary_fluxes(steady_run: Run, steady, h_mean, row: dict, diameter_m: float) -> dict:
    """`analysis.physics.fluxes.boundary_fluxes` of the steady window's cycles (phase 0), layers
    LAYER_DIAMETERS thick, the band at the push's failure angle (the pull's where the push has
    none), bins of D/2 along each section gathering the samples within D of it; each sample
    weighted by its grain's x-z area over the cycles and the pile's area fraction (the grains'
    area over the area under the mean free surface, wall to far end)."""
    start, step = cycle_displacements(steady_run.positions, steady.frames_per_cycle)
    alpha = row.get("alpha_push_deg", np.nan)
    if not np.isfinite(alpha):
        alpha = row.get("alpha_pull_deg", np.nan)
    wall = 0.0 if steady.wall_x is None else float(np.nanmedian(steady.wall_x[::steady.frames_per_cycle]))
    area = math.pi * np.asarray(steady.radius, float) ** 2
    ok = np.isfinite(h_mean)
    pile = float(np.trapezoid(h_mean[ok], steady.surface_x[ok])) + float(h_mean[ok][0]) * (steady.surface_x[ok][0] - wall)
    fraction = float(np.nansum(area)) / pile
    weight = area[None, :] / (start.shape[0] * fraction)
    return boundary_fluxes(start, step, weight, steady.surface_x, h_mean, alpha, LAYER_DIAMETERS * diameter_m,
                           0.5 * diameter_m, diameter_m, wall_x_m=wall)


def measure_run(path) -> tuple[dict, pd.DataFrame, dict]:
    """Measure one run from its HDF5 file.

    Returns (row, per_cycle, analyses): `row` the run's numbers (below), `per_cycle` a table
    indexed by cycle with beta_deg (phase 0), P_max_N, P_max_rel, P_min_rel, and `analyses`
    {"full": Analysis of all cycles, "steady": Analysis of the steady window}.

    row: n_cycles, steady_from_cycle; beta_initial_deg, beta_steady_deg (mean over the window,
    phase 0) and its SD over the window; P_max_rel_steady, P_max_N_steady, P_max_rel_first (cycle
    0); speed (mean `cell_speed` over the window's cells; speed_raw without the noise
    correction), roll_flux and counter_flux (`roll_fluxes`, m^2/cycle), D_xx, D_zz (+ _err) of
    the window; alpha_push_deg, alpha_pull_deg (median over the window's cycles); the
    `flow_by_region` numbers; the boundary fluxes (`steady_boundary_fluxes`: flux_wall,
    flux_surface, flux_band with _se, _section, _share, and bulk_flux_share); the first cycle's calibration (`calib_*`: P_passive_rel,
    P_active_rel, phi_from_ratio_deg); inertial_number_band_median (`analysis.physics.inertial`);
    and the run's wall time and particle-steps/s."""
    run = load(path)
    full = compute(run)
    c0 = steady_window(full.n_cycles)
    steady_run = from_cycle(run, c0)
    steady = compute(steady_run)
    per_cycle = slope_per_cycle(full.surface).to_frame()
    if full.force is not None:
        f = full.force[full.force["complete"]]
        per_cycle = per_cycle.join(f[["P_max_N", "P_max_rel", "P_min_rel"]], how="outer")
    window = per_cycle.loc[per_cycle.index >= c0]
    manifest = run.manifest or {}
    diameter = 2.0 * float(np.nanmedian(full.radius))
    row = {
        "n_cycles": full.n_cycles, "steady_from_cycle": c0,
        "beta_initial_deg": float(per_cycle["beta_deg"].iloc[0]),
        "beta_steady_deg": float(window["beta_deg"].mean()),
        "beta_steady_sd_deg": float(window["beta_deg"].std(ddof=1)) if len(window) > 1 else np.nan,
        "speed": float(np.nanmean(cell_speed(steady.field))),
        "speed_raw": mean_speed(steady.field),
        "divergence_ratio": steady.metrics.get("divergence_ratio"),
        **dict(zip(("roll_flux", "counter_flux"), roll_fluxes(steady.psi))),
        "wall_s": manifest.get("wall_s"), "particle_steps_per_s": manifest.get("particle_steps_per_s"),
        "n_grains": int(run.n_grains),
        # median over the band's grains of the steady window's half cycles (full's own window is c0 on)
        "inertial_number_band_median": full.metrics.get("inertial_number_band_median"),
        "psi6_mean": full.metrics.get("psi6_mean"), "psi6_mean_max": full.metrics.get("psi6_mean_max"),
    }
    for name in ("P_max_rel", "P_max_N"):
        if name in window:
            row[f"{name}_steady"] = float(window[name].mean())
    if "P_max_rel" in per_cycle:
        row["P_max_rel_first"] = float(per_cycle["P_max_rel"].iloc[0])
    if steady.D is not None:
        d = steady.D.loc["all"]
        row.update({k: float(d[k]) for k in ("D_xx", "D_xx_err", "D_zz", "D_zz_err")})
        row.update(roll_diffusion(steady.field, steady.D, diameter))
    if full.failure is not None:
        for half in ("push", "pull"):
            rows = full.failure[(full.failure["half"] == half) & (full.failure["cycle"] == 0)]
            row[f"alpha_{half}_first_deg"] = float(rows["alpha_deg"].iloc[0]) if len(rows) else np.nan
    if steady.failure is not None:
        for half in ("push", "pull"):
            rows = steady.failure[steady.failure["half"] == half]
            row[f"alpha_{half}_deg"] = float(rows["alpha_deg"].median()) if len(rows) else np.nan
    with np.errstate(invalid="ignore"):
        h_mean = np.nanmean(steady.surface_h[::steady.frames_per_cycle], axis=0)
    row.update(flow_by_region(steady.field, steady.surface_x, h_mean, LAYER_DIAMETERS * diameter))
    row.update(steady_boundary_fluxes(steady_run, steady, h_mean, row, diameter))
    try:
        cal = calibration.measure(run)
        row.update({f"calib_{k}": cal[k] for k in ("P_passive_rel", "P_active_rel", "phi_from_ratio_deg")})
    except (ValueError, KeyError, RuntimeError):
        pass  # the force series does not cover the first cycle: no calib_* numbers
    return row, per_cycle, {"full": full, "steady": steady}


def power_law(x, y) -> dict:
    """Exponent n of y = a x^n from a least-squares line through (log x, log y) of all points
    (each run one point), with its standard error; points with y <= 0 are left out."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = np.isfinite(x) & np.isfinite(y) & (x > 0) & (y > 0)
    if ok.sum() < 3 or np.unique(x[ok]).size < 2:
        return {"exponent": np.nan, "exponent_err": np.nan, "prefactor": np.nan, "points": int(ok.sum())}
    fit = stats.linregress(np.log(x[ok]), np.log(y[ok]))
    return {"exponent": float(fit.slope), "exponent_err": float(fit.stderr),
            "prefactor": float(np.exp(fit.intercept)), "points": int(ok.sum())}


def local_exponents(x, mean, sem) -> pd.DataFrame:
    """Exponent between consecutive levels of x: d ln y / d ln x from ensemble means, with the
    error propagated from their standard errors."""
    x, mean, sem = (np.asarray(a, float) for a in (x, mean, sem))
    order = np.argsort(x)
    x, mean, sem = x[order], mean[order], sem[order]
    rows = []
    for i in range(len(x) - 1):
        dlx = math.log(x[i + 1] / x[i])
        n = math.log(mean[i + 1] / mean[i]) / dlx if mean[i] > 0 and mean[i + 1] > 0 else np.nan
        err = math.hypot(sem[i] / mean[i], sem[i + 1] / mean[i + 1]) / dlx if np.isfinite(n) else np.nan
        rows.append({"x_from": x[i], "x_to": x[i + 1], "exponent": n, "exponent_err": err})
    return pd.DataFrame(rows)


def passive_curve(phi_deg: float, phi_w_deg: float, betas_deg) -> np.ndarray:
    """Coulomb's passive force (rho g h0^2/2 units) against the surface slope; NaN outside the
    theory's domain."""
    out = []
    for b in np.asarray(betas_deg, float):
        try:
            out.append(float(coulomb.passive_limit(phi_deg, phi_w_deg, float(b))[1]))
        except coulomb.InputError:
            out.append(np.nan)
    return np.array(out)
