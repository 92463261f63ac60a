"""Checks of consistency of a coarse-grained stress field against what must hold whatever the
model: the wall's contacts carry the wall force, a pile at rest carries its weight, and its
stress is symmetric. Functions over arrays and DataFrames; SI units, stress in Pa, compression
positive; fields (nz, nx) on cell centres x_m (nx,), z_m (nz,).
"""
from __future__ import annotations

import numpy as np
import pandas as pd
from scipy.constants import g as GRAVITY  # 9.80665 m/s^2

from .stress import StressInputError

SIGNIFICANT_FORCE = 0.05  # frames where |P| is below this fraction of the largest |P| are not rated


def wall_force_check(steps, contacts_fx_N, force: pd.DataFrame) -> pd.DataFrame:
    """The bulldozer contacts' summed x force against the stress module's P at the same steps.

    steps, contacts_fx_N: (F,) the contact frames' steps and the sum of their wall rows' fx (N,
    the force on the grains: +x when the wall pushes). force: the wall force series (columns
    step, P_N). Returns one row per step found in both: step, contacts_fx_N, P_N, rel_error
    (|sum - P| / |P|) and rated (|P| at least SIGNIFICANT_FORCE of the largest |P| among them: a
    relative error of a force near zero, at the pulled-back extreme, says little).
    """
    table = pd.DataFrame({"step": np.asarray(steps, np.int64),
                          "contacts_fx_N": np.asarray(contacts_fx_N, np.float64)})
    if "P_N" not in force or "step" not in force:
        raise StressInputError("force lacks the columns step and P_N")
    series = force[["step", "P_N"]].drop_duplicates("step", keep="last")
    table = table.merge(series, on="step", how="inner")
    with np.errstate(invalid="ignore", divide="ignore"):
        table["rel_error"] = np.abs(table["contacts_fx_N"] - table["P_N"]) / np.abs(table["P_N"])
    top = float(np.abs(table["P_N"]).max()) if len(table) else 0.0
    table["rated"] = (np.abs(table["P_N"]) >= SIGNIFICANT_FORCE * top) & (top > 0)
    return table


def overburden_profile(x_m, z_m, sigma_zz, density_kg_m3, surface_x_m, surface_h_m, *,
                       x_range_m: tuple[float, float], margin_m: float,
                       bulk_density_kg_m3: float | None = None) -> pd.DataFrame:
    """Vertical stress against the weight above, row by row, in a part of a pile at rest.

    Over the cells with x within x_range_m and z between margin_m above the floor and margin_m
    below the free surface h(x) (surface_h_m at surface_x_m, interpolated), each row z gives
    the mean sigma_zz, the mean weight of the column above, g int_z^inf rho dz (of the
    coarse-grained density: it needs no surface), and, with bulk_density_kg_m3, the mean of
    rho_bulk g (h(x) - z). Columns: z_m, depth_m (mean h - z), n_cells, sigma_zz_Pa,
    weight_Pa, bulk_weight_Pa (NaN without a bulk density). Empty if no cell qualifies.
    """
    x, z = np.asarray(x_m, np.float64), np.asarray(z_m, np.float64)
    szz, rho = np.asarray(sigma_zz, np.float64), np.asarray(density_kg_m3, np.float64)
    if szz.shape != (z.size, x.size) or rho.shape != szz.shape:
        raise StressInputError(f"sigma_zz {szz.shape} and density {rho.shape} must be (nz, nx) = {(z.size, x.size)}")
    dz = z[1] - z[0]
    # weight of the column above each cell centre: the cells above it whole, half of its own
    above = np.flip(np.cumsum(np.flip(rho, axis=0), axis=0), axis=0) - 0.5 * rho
    weight = GRAVITY * dz * above
    h = np.interp(x, np.asarray(surface_x_m, np.float64), np.nan_to_num(np.asarray(surface_h_m, np.float64), nan=-np.inf))
    columns = (x >= x_range_m[0]) & (x <= x_range_m[1]) & np.isfinite(h)
    inside = columns[None, :] & (z[:, None] >= margin_m) & (z[:, None] <= h[None, :] - margin_m)
    rows = np.flatnonzero(inside.any(axis=1))
    depth = h[None, :] - z[:, None]
    bulk = np.nan if bulk_density_kg_m3 is None else float(bulk_density_kg_m3)

    def mean(a, r):
        return float(a[r][inside[r]].mean())

    return pd.DataFrame({
        "z_m": z[rows],
        "depth_m": [mean(depth, r) for r in rows],
        "n_cells": [int(inside[r].sum()) for r in rows],
        "sigma_zz_Pa": [mean(szz, r) for r in rows],
        "weight_Pa": [mean(weight, r) for r in rows],
        "bulk_weight_Pa": [bulk * GRAVITY * mean(depth, r) for r in rows],
    })


def asymmetry(sigma_xz, sigma_zx, sigma_zz, mask) -> float:
    """Mean |sigma_xz - sigma_zx| over the cells of `mask`, relative to their mean |sigma_zz|
    (0 for a symmetric stress); NaN when the mask is empty or carries no stress."""
    mask = np.asarray(mask, bool)
    scale = float(np.abs(np.asarray(sigma_zz)[mask]).mean()) if mask.any() else 0.0
    if not scale > 0:
        return float("nan")
    return float(np.abs(np.asarray(sigma_xz) - np.asarray(sigma_zx))[mask].mean() / scale)
