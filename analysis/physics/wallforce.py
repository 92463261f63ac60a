"""Wall force per cycle: P at the two extremes of the stroke and its maximum and minimum, in
newtons and in the paper's unit rho g h0^2 / 2 times the layer thickness (its "hardening").

The force series is a DataFrame with columns step, time_s, wall_x_m, P_N, cycle, phase; phase
in radians within the cycle, 0 = pulled back, pi = pushed. P > 0 when the wall pushes the
grains toward +x.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy.constants import g as STANDARD_GRAVITY_M_S2  # the gravity of the decks too


def force_unit_N(bulk_density_kg_m3, h0_m, thickness_m, g_m_s2=STANDARD_GRAVITY_M_S2):
    """rho g h0^2 / 2 times the thickness, N; rho is the bulk density (grain density times
    packing fraction), h0 the pile height at the wall."""
    return bulk_density_kg_m3 * g_m_s2 * np.square(h0_m) / 2 * thickness_m


def force_per_cycle(force, bulk_density_kg_m3, h0_m, thickness_m,
                    g_m_s2=STANDARD_GRAVITY_M_S2):
    """Wall force at the extremes, and its maximum and minimum, per cycle.

    Parameters
    ----------
    force : DataFrame with columns P_N, cycle, phase (rad)
    bulk_density_kg_m3, thickness_m : floats
    h0_m : pile height at the wall, m: a float, or a Series indexed by cycle

    Returns
    -------
    DataFrame indexed by cycle with columns P_pulled_N and P_pushed_N (the samples nearest to
    phase 0 and pi, NaN if none is within the median sampling interval), P_max_N, P_min_N, the
    same four divided by `force_unit_N` (suffix _rel instead of _N), n_samples, and complete
    (the samples span the whole cycle, to within two median sampling intervals).
    """
    by_cycle = force.groupby("cycle")
    phase = by_cycle["phase"]
    interval = phase.diff().median()
    table = pd.DataFrame({
        "P_pulled_N": _nearest(force, 0.0, interval),
        "P_pushed_N": _nearest(force, np.pi, interval),
        "P_max_N": by_cycle["P_N"].max(),
        "P_min_N": by_cycle["P_N"].min(),
    })
    unit = force_unit_N(bulk_density_kg_m3, h0_m, thickness_m, g_m_s2)
    for name in list(table.columns):
        table[name.replace("_N", "_rel")] = table[name] / unit
    table["n_samples"] = by_cycle.size()
    table["complete"] = (phase.max() - phase.min()) >= 2 * np.pi - 2 * interval
    return table


def _nearest(force, phase, interval):
    """P of the sample nearest to ``phase`` in each cycle; NaN if none is within ``interval``."""
    distance = (force["phase"] - phase).abs()
    nearest = distance.groupby(force["cycle"]).idxmin()
    p = force.loc[nearest, "P_N"].where(distance[nearest] <= interval * (1 + 1e-9))
    return pd.Series(p.to_numpy(), index=nearest.index)
