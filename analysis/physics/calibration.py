"""Macroscopic friction angles of a simulated packing from its first push and pull.

The paper's phi and phi_w are macroscopic. A run's first cycle starts from a flat pile
(beta = 0): the push drives it to passive failure and the pull to active failure, so the wall
forces at the end of each half (P_passive, P_active) measure the packing against Coulomb's
wedge. Their ratio does not depend on the bulk density or h0, so with phi_w given it fixes phi;
the two forces in units of rho_bulk g h0^2/2 x thickness fix phi and phi_w together.
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
from scipy.optimize import brentq, least_squares

from analysis.physics.convection import X, Z
from analysis.physics.coulomb import active_limit, passive_limit
from analysis.physics.wallforce import force_unit_N

TAIL = 0.3  # the last 30% of each half cycle: failure is reached, the wall still moves


def first_cycle_forces(force: pd.DataFrame, steps_per_half_cycle: int, tail: float = TAIL) -> tuple[float, float]:
    """(P_passive_N, P_active_N): median wall force over the tail of the first push and pull
    (the median, as the force of a small pile jumps with every slip)."""
    step = force["step"].to_numpy()
    P = force["P_N"].to_numpy()
    n = steps_per_half_cycle
    push = (step > (1 - tail) * n) & (step <= n)
    pull = (step > (2 - tail) * n) & (step <= 2 * n)
    if not push.any() or not pull.any():
        raise ValueError("the force series does not cover the first cycle")
    return float(np.median(P[push])), float(np.median(P[pull]))


def pile_bulk(positions, radius_m, density_kg_m3, thickness_m, diameter_m):
    """(h0_m, bulk density kg/m^3) of a flat settled pile: h0 is the mean height of the grain
    tops within 3 D of the wall; the bulk density is the grains' mass over the pile's volume
    (length from the wall to the last grain, height h0, times the layer thickness)."""
    pos = np.asarray(positions)
    r = np.asarray(radius_m)
    tops = pos[:, Z] + r
    near = pos[:, X] < 3 * diameter_m
    # the top layer near the wall: the highest grain of each D-wide column
    cols = np.floor(pos[near, X] / diameter_m).astype(int)
    h0 = float(np.mean([tops[near][cols == c].max() for c in np.unique(cols)]))
    length = float((pos[:, X] + r).max())
    mass = density_kg_m3 * np.pi * np.sum(r**2) * thickness_m
    return h0, float(mass / (length * h0 * thickness_m))


def phi_from_ratio(ratio: float, phi_w_deg: float) -> float:
    """phi (deg) such that P_passive / P_active of Coulomb's wedge (beta = 0) equals `ratio`."""
    def f(phi):
        return passive_limit(phi, phi_w_deg)[1] / active_limit(phi, phi_w_deg)[1] - ratio

    lo, hi = 0.5, 89.0 - phi_w_deg - 0.5
    if f(lo) > 0:
        raise ValueError(f"ratio {ratio:.3g} is below the wedge's smallest for phi_w = {phi_w_deg} deg")
    if f(hi) < 0:
        raise ValueError(f"ratio {ratio:.3g} is above the wedge's largest for phi_w = {phi_w_deg} deg")
    return float(brentq(f, lo, hi, xtol=1e-10))


def angles_from_forces(P_passive_rel: float, P_active_rel: float) -> tuple[float, float]:
    """(phi, phi_w) in degrees fitting both forces (units of rho g h0^2/2) to the wedge at beta = 0."""
    def residual(p):
        phi, phi_w = p
        return [math.log(passive_limit(phi, phi_w)[1] / P_passive_rel),
                math.log(active_limit(phi, phi_w)[1] / P_active_rel)]

    fit = least_squares(residual, x0=[25.0, 10.0], bounds=([1.0, 0.0], [60.0, 28.0]), xtol=1e-12)
    return float(fit.x[0]), float(fit.x[1])


def measure(run) -> dict:
    """The macroscopic angles of a loaded run (analysis.load) from its first cycle."""
    m = run.manifest or {}
    scene, derived = m["scene"], m["derived"]
    n_half = int(derived["steps_per_half_cycle"])
    P_pass, P_act = first_cycle_forces(run.force, n_half)
    grains = scene["grains"]
    h0, rho_b = pile_bulk(run.positions[0], run.radius, grains["density_kg_m3"], derived["thickness_m"],
                          grains["diameter_m"])
    unit = force_unit_N(rho_b, h0, derived["thickness_m"])
    phi_w_contact = scene["material"]["wall_friction_deg"]
    out = {"P_passive_N": P_pass, "P_active_N": P_act, "ratio": P_pass / P_act, "h0_m": h0,
           "bulk_density_kg_m3": rho_b, "force_unit_N": unit, "P_passive_rel": P_pass / unit,
           "P_active_rel": P_act / unit, "wall_friction_contact_deg": phi_w_contact,
           "phi_from_ratio_deg": phi_from_ratio(P_pass / P_act, phi_w_contact)}
    try:
        out["phi_deg"], out["phi_w_deg"] = angles_from_forces(P_pass / unit, P_act / unit)
    except ValueError:
        out["phi_deg"] = out["phi_w_deg"] = None
    return out
