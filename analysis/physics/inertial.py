"""The inertial number measured in the shear band, grain by grain, half cycle by half cycle.

    I = gamma_dot d / sqrt(p / rho_grain)

gamma_dot is the mean shear-strain rate of the half cycle: the largest engineering shear strain
of the displacement field between its two extremes (`surface.half_cycle_strains`, max_shear) over
the half cycle's duration, 1/s; d the grain's diameter, m; p the lithostatic pressure at the
grain, rho_bulk g (depth below the free surface) plus the load of a lid, Pa; rho_grain the
grains' material density, kg/m^3. The band's grains are those whose start position lies in a
band cell (the cell of largest shear strain of each column near the wall, the cells the strain
failure angle is fitted to). Quasi-static below about 1e-3, dynamic above about 1e-2.
"""
from __future__ import annotations

import numpy as np
import pandas as pd
from scipy.constants import g as GRAVITY_M_S2

from analysis.physics.convection import X, Z
from analysis.physics.surface import half_cycle_strains

COLUMNS = ("cycle", "half", "grain", "x_m", "z_m", "depth_m", "strain", "strain_rate_per_s",
           "pressure_Pa", "inertial_number")


def band_inertial_numbers(positions, radius_m, wall_x_m, time_s, frames_per_cycle=2, *,
                          grain_density_kg_m3, bulk_density_kg_m3, surface_x_m, surface_h_m,
                          overload_Pa=0.0, bin_m=None, reach_m=None) -> pd.DataFrame:
    """The inertial number of every grain of the shear band of every half cycle.

    Parameters
    ----------
    positions : array (frames, grains, 3), m, frame 0 at phase 0
    radius_m : array (grains,), m
    wall_x_m : array (frames,), wall face position, m
    time_s : array (frames,), s: a half cycle lasts time_s[end] - time_s[start]
    grain_density_kg_m3, bulk_density_kg_m3 : material and bulk densities
    surface_x_m, surface_h_m : free-surface bin centres (bins,) and heights (frames, bins), m
    overload_Pa : vertical stress added at every depth (a lid's weight over its area), Pa
    bin_m, reach_m : cell size and reach of the band, as `surface.shear_band_angles`

    Returns
    -------
    DataFrame, one row per band grain and half cycle (COLUMNS): the cycle, the half ("push" or
    "pull"), the grain's index in `positions`, its start position and depth below the surface
    (at least its radius), the strain of its cell over the half cycle, that strain over the
    half cycle's duration, the pressure and I, in time order.
    """
    positions = np.asarray(positions, dtype=float)
    radius_m = np.asarray(radius_m, dtype=float)
    time_s = np.asarray(time_s, dtype=float)
    surface_h_m = np.atleast_2d(surface_h_m)
    parts = []
    for s in half_cycle_strains(positions, wall_x_m, frames_per_cycle, bin_m, reach_m):
        nz = len(s.z_edges) - 1
        grain = np.flatnonzero(np.isin(s.cell, s.band_columns * nz + s.band_rows))
        strain = s.max_shear.ravel()[s.cell[grain]]
        x, z = positions[s.start, grain, X], positions[s.start, grain, Z]
        h = surface_h_m[s.start]
        known = np.isfinite(h)
        depth = np.maximum(np.interp(x, surface_x_m[known], h[known]) - z, radius_m[grain])
        pressure = bulk_density_kg_m3 * GRAVITY_M_S2 * depth + overload_Pa
        rate = strain / (time_s[s.end] - time_s[s.start])
        parts.append(pd.DataFrame({
            "frame": s.start, "cycle": s.start // frames_per_cycle, "half": s.half, "grain": grain,
            "x_m": x, "z_m": z, "depth_m": depth, "strain": strain, "strain_rate_per_s": rate,
            "pressure_Pa": pressure,
            "inertial_number": rate * 2 * radius_m[grain] / np.sqrt(pressure / grain_density_kg_m3),
        }))
    if not parts:
        return pd.DataFrame(columns=list(COLUMNS))
    table = pd.concat(parts).sort_values("frame", kind="stable")
    return table.drop(columns="frame").reset_index(drop=True)


def band_summary(table: pd.DataFrame | None, first_cycle: int = 0) -> dict:
    """Median and 90th percentile of I over the band's grains of the half cycles from
    `first_cycle` on (the steady window), and how many (grain, half cycle) values they pool;
    None and 0 without a table or a finite value."""
    values = np.zeros(0) if table is None else \
        table.loc[table["cycle"] >= first_cycle, "inertial_number"].to_numpy(float)
    values = values[np.isfinite(values)]
    if not len(values):
        return {"inertial_number_band_median": None, "inertial_number_band_p90": None,
                "inertial_number_band_samples": 0}
    return {"inertial_number_band_median": float(np.median(values)),
            "inertial_number_band_p90": float(np.percentile(values, 90)),
            "inertial_number_band_samples": int(len(values))}
