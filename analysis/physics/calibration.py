"""Macroscopic friction angles of a simulated packing from its first push and pull.

The paper's phi and phi_w are macroscopic. A run's first cycle starts from a flat pile
(beta = 0): the push drives it to passive failure and the pull to active failure, so the wall
forces at the end of each half (P_passive, P_active) measure the packing against Coulomb's
wedge. Each force is divided by rho_bulk g h^2/2 x thickness with h the height at the wall at the
end of its own half (the pushed pile stands higher at the wall than the settled one, and P ~ h^2).
The ratio of the two normalised forces does not depend on the bulk density, so with phi_w given it
fixes phi; the two forces of an ensemble of runs fix phi and phi_w together, with their covariance.
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
from scipy import stats
from scipy.optimize import brentq, least_squares

from analysis.physics.convection import X, Z
from analysis.physics.coulomb import active_limit, cyclic_solution, passive_limit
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


def height_at_wall(positions, radius_m, wall_x_m: float, diameter_m: float) -> float:
    """Pile height (m) at the wall's face: the mean top of the highest grain of each D-wide
    column within 3 D of the face at x = wall_x_m."""
    pos = np.asarray(positions)
    tops = pos[:, Z] + np.asarray(radius_m)
    dx = pos[:, X] - wall_x_m
    near = (dx >= -0.5 * diameter_m) & (dx < 3 * diameter_m)
    if not near.any():
        raise ValueError(f"no grain within 3 D of the wall's face at x = {wall_x_m} m")
    cols = np.floor(np.maximum(dx[near], 0) / diameter_m).astype(int)
    return float(np.mean([tops[near][cols == c].max() for c in np.unique(cols)]))


def pile_bulk(positions, radius_m, density_kg_m3, thickness_m, diameter_m):
    """(h0_m, bulk density kg/m^3) of a flat settled pile: h0 is the height at the wall at rest
    (`height_at_wall`, x = 0); the bulk density is the grains' mass over the pile's volume
    (length from the wall to the last grain, height h0, times the layer thickness)."""
    pos = np.asarray(positions)
    r = np.asarray(radius_m)
    h0 = height_at_wall(pos, r, 0.0, diameter_m)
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


# The joint fit's search domain: phi within PHI_RANGE_DEG, phi_w within [0, min(phi, 90 - margin - phi)]:
# a wall rougher than the packing fails inside the packing beside it (phi_w <= phi), and at
# phi + phi_w = 90 every passive plane locks. Searched as (phi, u) in a box, phi_w = u x that ceiling.
PHI_RANGE_DEG = (1.0, 60.0)
LOCK_MARGIN_DEG = 0.5


def _wall_ceiling(phi: float) -> tuple[float, float]:
    """The largest phi_w searched at this phi and its derivative in phi."""
    edge = 90.0 - LOCK_MARGIN_DEG
    return (phi, 1.0) if phi <= edge / 2 else (edge - phi, -1.0)


def _angles(q) -> tuple[float, float]:
    phi, u = float(q[0]), float(q[1])
    return phi, u * _wall_ceiling(phi)[0]


def _search(residual_of_angles):
    """least_squares over the domain above; returns (fit, phi, phi_w, d(phi, phi_w)/d(phi, u))."""
    fit = least_squares(lambda q: residual_of_angles(*_angles(q)), x0=[25.0, 0.4],
                        bounds=([PHI_RANGE_DEG[0], 0.0], [PHI_RANGE_DEG[1], 1.0]), xtol=1e-12)
    phi, phi_w = _angles(fit.x)
    ceiling, slope = _wall_ceiling(phi)
    jac = np.array([[1.0, 0.0], [fit.x[1] * slope, ceiling]])
    return fit, phi, phi_w, jac


def angles_from_forces(P_passive_rel: float, P_active_rel: float) -> tuple[float, float]:
    """(phi, phi_w) in degrees fitting both forces (units of rho g h0^2/2) to the wedge at beta = 0."""
    def residual(phi, phi_w):
        return [math.log(passive_limit(phi, phi_w)[1] / P_passive_rel),
                math.log(active_limit(phi, phi_w)[1] / P_active_rel)]

    _, phi, phi_w, _ = _search(residual)
    return phi, phi_w


def fit_angles(P_passive_rel, P_active_rel, confidence: float = 0.95) -> dict:
    """phi and phi_w (deg) fitted jointly to an ensemble's normalised forces, with uncertainty.

    One (P_passive, P_active) pair per run, in rho g h^2/2. The wedge is fitted to the mean of the
    log forces, each residual divided by its standard error over the runs; two forces and two
    angles make the fit exact, and the covariance (J^T J)^-1 of scipy's least squares propagates
    the ensemble's scatter to the angles. Intervals use Student's t with n - 1 degrees of freedom.
    With one run there is no uncertainty (the sd and interval entries are None). `at_bound` is
    true when the fit sits on the edge of the search domain (phi within [1, 60] deg, phi_w within
    [0, min(phi, 89.5 - phi)]: `_search`), where the covariance means nothing.
    """
    lp = np.log(np.atleast_1d(np.asarray(P_passive_rel, dtype=float)))
    la = np.log(np.atleast_1d(np.asarray(P_active_rel, dtype=float)))
    if lp.shape != la.shape or lp.size == 0 or not (np.all(np.isfinite(lp)) and np.all(np.isfinite(la))):
        raise ValueError("P_passive_rel and P_active_rel must pair up, one finite force > 0 per run")
    n = lp.size
    se = (np.array([lp.std(ddof=1), la.std(ddof=1)]) / np.sqrt(n)) if n > 1 else np.ones(2)
    if np.any(se == 0):
        raise ValueError("the runs' forces do not scatter at all: no uncertainty can be estimated")
    target = np.array([lp.mean(), la.mean()])

    def residual(phi, phi_w):
        return (np.log([passive_limit(phi, phi_w)[1], active_limit(phi, phi_w)[1]]) - target) / se

    fit, phi, phi_w, jac_angles = _search(residual)
    lo, hi = np.array([PHI_RANGE_DEG[0], 0.0]), np.array([PHI_RANGE_DEG[1], 1.0])
    out = {"phi_deg": phi, "phi_w_deg": phi_w, "n": n, "confidence": confidence,
           "at_bound": bool(np.any(np.isclose(fit.x, lo, atol=1e-6) | np.isclose(fit.x, hi, atol=1e-6))),
           "phi_sd_deg": None, "phi_w_sd_deg": None, "correlation": None, "covariance": None,
           "phi_half_width_deg": None, "phi_w_half_width_deg": None}
    if n > 1:
        cov = jac_angles @ np.linalg.inv(fit.jac.T @ fit.jac) @ jac_angles.T   # in (phi, phi_w)
        sd = np.sqrt(np.diag(cov))
        t = stats.t.ppf(0.5 + confidence / 2, n - 1)
        out.update(phi_sd_deg=float(sd[0]), phi_w_sd_deg=float(sd[1]),
                   correlation=float(cov[0, 1] / (sd[0] * sd[1])), covariance=cov.tolist(),
                   phi_half_width_deg=float(t * sd[0]), phi_w_half_width_deg=float(t * sd[1]))
    return out


def cyclic_uncertainty(phi_deg: float, phi_w_deg: float, covariance, step_deg: float = 1e-3) -> dict:
    """beta_cyclic, alpha_cyclic (deg) and P_passive(beta_cyclic) with standard uncertainties
    propagated from the covariance of (phi, phi_w) (deg^2) through central differences."""
    def values(phi, phi_w):
        sol = cyclic_solution(phi, phi_w)
        if sol.alpha_deg is None:
            raise ValueError(f"no cyclic solution near phi = {phi:g}, phi_w = {phi_w:g} deg: {sol.reason}")
        return np.array([sol.beta_deg, sol.alpha_deg, sol.P_passive])

    centre = values(phi_deg, phi_w_deg)
    jac = np.column_stack([(values(phi_deg + step_deg * e0, phi_w_deg + step_deg * e1)
                            - values(phi_deg - step_deg * e0, phi_w_deg - step_deg * e1)) / (2 * step_deg)
                           for e0, e1 in ((1, 0), (0, 1))])
    sd = np.sqrt(np.diag(jac @ np.asarray(covariance, dtype=float) @ jac.T))
    names = ("beta_cyclic_deg", "alpha_cyclic_deg", "P_passive_cyclic")
    return {**{k: float(v) for k, v in zip(names, centre)}, **{k + "_sd": float(v) for k, v in zip(names, sd)}}


def measure(run) -> dict:
    """The macroscopic angles of a loaded run (analysis.load) from its first cycle.

    The push force is normalised by the height at the wall at the pushed extreme (frame 1, the
    wall's face at the stroke), the pull force by the height at frame 2 (the face back at 0);
    `h0_m` is the settled pile's height (frame 0), which sets the bulk density.
    """
    m = run.manifest or {}
    scene, derived = m["scene"], m["derived"]
    n_half = int(derived["steps_per_half_cycle"])
    P_pass, P_act = first_cycle_forces(run.force, n_half)
    grains = scene["grains"]
    D, thickness = grains["diameter_m"], derived["thickness_m"]
    if run.positions.shape[0] < 3:
        raise ValueError("the run has fewer than 3 frames: the first cycle's heights at the wall are missing")
    h0, rho_b = pile_bulk(run.positions[0], run.radius, grains["density_kg_m3"], thickness, D)
    h_push = height_at_wall(run.positions[1], run.radius, scene["bulldozer"]["amplitude_m"], D)
    h_pull = height_at_wall(run.positions[2], run.radius, 0.0, D)
    unit_push, unit_pull = force_unit_N(rho_b, h_push, thickness), force_unit_N(rho_b, h_pull, thickness)
    phi_w_contact = scene["material"]["wall_friction_deg"]
    rel_p, rel_a = P_pass / unit_push, P_act / unit_pull
    out = {"P_passive_N": P_pass, "P_active_N": P_act, "ratio": P_pass / P_act, "ratio_rel": float(rel_p / rel_a),
           "h0_m": h0, "h_push_m": h_push, "h_pull_m": h_pull, "bulk_density_kg_m3": rho_b,
           "force_unit_N": force_unit_N(rho_b, h0, thickness), "P_passive_rel": rel_p, "P_active_rel": rel_a,
           "wall_friction_contact_deg": phi_w_contact,
           "phi_from_ratio_deg": phi_from_ratio(rel_p / rel_a, phi_w_contact)}
    try:
        out["phi_deg"], out["phi_w_deg"] = angles_from_forces(rel_p, rel_a)
    except ValueError:
        out["phi_deg"] = out["phi_w_deg"] = None
    return out
