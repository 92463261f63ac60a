"""Coulomb wedge theory of a granular embankment behind a vertical wall (Evesque 2005, sections 1-2).

The sliding block is the triangle between the wall (height h0), the free surface z = h0 + x tan(beta)
and a failure plane z = x tan(alpha) through the wall's foot. Its weight is
W = rho g h0^2 / (2 (tan alpha - tan beta)) per unit thickness. Force balance with full friction
on the plane (phi) and on the wall (phi_w) gives the horizontal force P the wall exerts on the grains:

    passive (push, the block slides up):    P = W sin(alpha + phi) cos(phi_w) / cos(alpha + phi + phi_w)
    active  (retain, the block slides down): P = W sin(alpha - phi) cos(phi_w) / cos(alpha - phi - phi_w)

Forces are in units of rho g h0^2 / 2 per unit thickness (`to_newtons` converts); angles are in
degrees (conventions: alpha from the horizontal rising into the pile, beta positive when the
surface rises away from the wall). The limit is the minimum of the passive force and the maximum
of the active force over alpha; the cyclic solution (Eqs. 3-4) is the slope beta at which both
optima fall on the same alpha. See docs/theory.md for the derivations.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.constants import g as STANDARD_GRAVITY
from scipy.optimize import brentq

from ..errors import InvalidParameter


class InputError(InvalidParameter):
    """An input outside the theory's domain: names the parameter, the value and the rule."""


def _check(name: str, value, bad, rule: str) -> None:
    """Raise InputError on the first element of `value` where the boolean array `bad` holds."""
    bad = np.asarray(bad)
    if bad.any():
        first = np.broadcast_to(np.asarray(value, dtype=float), bad.shape)[bad].flat[0]
        raise InputError(name, float(first), rule)


def _as_deg(name: str, value) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    _check(name, arr, ~np.isfinite(arr), "must be a finite angle in degrees")
    return arr


def _angles(phi_deg, phi_w_deg, beta_deg=0.0):
    """Validated (phi, phi_w, beta) in degrees, broadcast together."""
    phi, phi_w, beta = (_as_deg(n, v) for n, v in
                        (("phi_deg", phi_deg), ("phi_w_deg", phi_w_deg), ("beta_deg", beta_deg)))
    phi, phi_w, beta = np.broadcast_arrays(phi, phi_w, beta)
    _check("phi_deg", phi, (phi <= 0) | (phi >= 90), "must lie within (0, 90) degrees")
    _check("phi_w_deg", phi_w, (phi_w < 0) | (phi_w >= 90), "must lie within [0, 90) degrees")
    _check("beta_deg", beta, np.abs(beta) >= phi,
           "must satisfy |beta| < phi: a free surface steeper than the friction angle is not stable")
    return phi, phi_w, beta


def _alpha(alpha_deg, beta):
    alpha = _as_deg("alpha_deg", alpha_deg)
    _check("alpha_deg", alpha, (alpha < 0) | (alpha >= 90), "must lie within [0, 90) degrees")
    _check("alpha_deg", alpha, alpha <= beta,
           "must be > beta_deg: the failure plane must meet the free surface")
    return alpha


def _scalar_or_array(x: np.ndarray):
    return x[()] if x.ndim == 0 else x


def _force(alpha, phi, phi_w, beta, sign):
    """P(alpha) / (rho g h0^2 / 2); sign = +1 passive, -1 active. Arguments in radians."""
    weight = np.cos(alpha) * np.cos(beta) / np.sin(alpha - beta)  # = 1 / (tan alpha - tan beta)
    return weight * np.sin(alpha + sign * phi) * np.cos(phi_w) / np.cos(alpha + sign * (phi + phi_w))


def passive_force(alpha_deg, phi_deg, phi_w_deg, beta_deg=0.0):
    """Horizontal wall force, in rho g h0^2/2, that makes the block above the plane alpha slide up.

    +inf where alpha + phi + phi_w >= 90 deg: friction on the wall and the plane then locks the
    block and no finite push makes it slide along that plane.
    """
    phi, phi_w, beta = _angles(phi_deg, phi_w_deg, beta_deg)
    alpha = _alpha(alpha_deg, beta)
    a, f, w, b = np.radians(np.broadcast_arrays(alpha, phi, phi_w, beta))
    with np.errstate(divide="ignore", invalid="ignore"):
        p = np.where(a + f + w < np.pi / 2, _force(a, f, w, b, +1), np.inf)
    return _scalar_or_array(p)


def active_force(alpha_deg, phi_deg, phi_w_deg, beta_deg=0.0):
    """Horizontal wall force, in rho g h0^2/2, that holds the block above the plane alpha from
    sliding down. Negative for alpha < phi: that block stands without the wall."""
    phi, phi_w, beta = _angles(phi_deg, phi_w_deg, beta_deg)
    alpha = _alpha(alpha_deg, beta)
    a, f, w, b = np.radians(np.broadcast_arrays(alpha, phi, phi_w, beta))
    return _scalar_or_array(_force(a, f, w, b, -1))


def _stationarity(alpha, phi, phi_w, beta, sign):
    """d ln P / d alpha times a factor that is positive on the wedge's domain (radians).

    Smooth (no poles), so a bracketing root finder applies directly.
    """
    return (np.cos(phi_w) * np.cos(alpha) * np.sin(alpha - beta)
            - np.cos(beta) * np.sin(alpha + sign * phi) * np.cos(alpha + sign * (phi + phi_w)))


def _optimum(lo, hi, phi, phi_w, beta, sign):
    """Root of the stationarity condition in [lo, hi] for every element (radians); lo where the
    condition keeps one sign, which happens only for passive failure with beta < 0: the
    optimum plane is then the floor."""
    alpha = np.empty(phi.shape)
    for i in np.ndindex(phi.shape):
        args = (phi[i], phi_w[i], beta[i], sign)
        if _stationarity(lo[i], *args) * _stationarity(hi[i], *args) > 0:
            alpha[i] = lo[i]
        else:
            alpha[i] = brentq(_stationarity, lo[i], hi[i], args=args, xtol=1e-15, rtol=1e-15)
    return alpha


def passive_limit(phi_deg, phi_w_deg, beta_deg=0.0):
    """(alpha_deg, P) of passive failure: the plane through the wall's foot minimising the push.

    The stationarity condition has exactly one root between alpha = max(beta, 0) and
    alpha = 90 - phi - phi_w, where the force is infinite at both ends, so that root is the
    minimum. For beta < 0 the minimum can sit on the floor (alpha = 0), which is then returned.
    Raises InputError when phi + phi_w + max(beta, 0) >= 90: every plane locks.
    """
    phi, phi_w, beta = _angles(phi_deg, phi_w_deg, beta_deg)
    locking = phi + phi_w + np.maximum(beta, 0)
    _check("phi_deg + phi_w_deg + max(beta_deg, 0)", locking, locking >= 90,
           "must be < 90 degrees for a finite passive force (every plane locks against the wall)")
    f, w, b = np.radians([phi, phi_w, beta])
    alpha = _optimum(np.maximum(b, 0), np.pi / 2 - f - w, f, w, b, +1)
    return _scalar_or_array(np.degrees(alpha)), _scalar_or_array(_force(alpha, f, w, b, +1))


def active_limit(phi_deg, phi_w_deg, beta_deg=0.0):
    """(alpha_deg, P) of active failure: the plane through the wall's foot maximising the
    retaining force. The force is zero at alpha = phi, positive above, and tends to zero at
    alpha = 90 deg, with a single stationary point in between: the maximum."""
    phi, phi_w, beta = _angles(phi_deg, phi_w_deg, beta_deg)
    f, w, b = np.radians([phi, phi_w, beta])
    alpha = _optimum(f, np.full_like(f, np.pi / 2), f, w, b, -1)
    return _scalar_or_array(np.degrees(alpha)), _scalar_or_array(_force(alpha, f, w, b, -1))


def cyclic_root(phi_deg, phi_w_deg):
    """(alpha_deg, beta_deg) solving Eqs. 4a and 4b, whether or not it is physical.

    Eq. 4a reduces to cos(2 alpha) = sin(phi_w) / sin(2 phi + phi_w): its roots are
    alpha = +-alpha0 + k 180 deg, and only one lies in (0, 90) deg, a plane rising into the pile.
    NaN where that root does not exist (|cos 2 alpha| > 1 or sin(2 phi + phi_w) <= 0).
    Eq. 4b then gives tan(beta) = tan(alpha) - sin(alpha + phi) cos(alpha + phi + phi_w)
    / (cos^2(alpha) cos(phi_w)).
    """
    phi, phi_w, _ = _angles(phi_deg, phi_w_deg)
    f, w = np.radians([phi, phi_w])
    s = np.sin(2 * f + w)
    with np.errstate(divide="ignore", invalid="ignore"):
        c = np.where(s > 0, np.sin(w) / s, np.nan)
        a = np.where(np.abs(c) <= 1, 0.5 * np.arccos(np.clip(c, -1, 1)), np.nan)
        tan_b = np.tan(a) - np.sin(a + f) * np.cos(a + f + w) / (np.cos(a) ** 2 * np.cos(w))
    return _scalar_or_array(np.degrees(a)), _scalar_or_array(np.degrees(np.arctan(tan_b)))


@dataclass(frozen=True)
class CyclicSolution:
    """The slope under cyclic bulldozing and the forces at that slope (rho g h0^2/2).

    All numbers are None and `reason` says why when no physical solution exists.
    """
    alpha_deg: float | None
    beta_deg: float | None
    P_passive: float | None
    P_active: float | None
    reason: str | None = None


def cyclic_solution(phi_deg: float, phi_w_deg: float) -> CyclicSolution:
    """The cyclic solution of Eqs. 3-4 for one (phi, phi_w), with the paper's validity rules.

    The root of `cyclic_root` is physical when beta < phi (a stable free surface) and
    alpha > beta (a finite sliding block). Eq. 4b gives alpha > beta exactly when
    alpha + phi + phi_w < 90 deg, i.e. when the root is the passive minimum, and both rules hold
    exactly when 2 phi + phi_w < 90 deg (then also alpha > phi: it is the active maximum).
    Beyond, the root is a stationary point of the force formulas continued outside the wedge's
    domain, with alpha <= beta, not a failure mechanism.
    """
    phi, phi_w, _ = _angles(phi_deg, phi_w_deg)
    if phi.ndim or phi_w.ndim:
        raise InputError("phi_deg, phi_w_deg", (phi.tolist(), phi_w.tolist()),
                         "cyclic_solution takes scalars; use cyclic_root for arrays")
    alpha, beta = (float(v) for v in cyclic_root(phi, phi_w))
    none = dict(alpha_deg=None, beta_deg=None, P_passive=None, P_active=None)
    if np.isnan(alpha):
        return CyclicSolution(**none, reason=(
            f"Eq. 4a has no root with 0 < alpha < 90 deg: sin(phi_w) > sin(2 phi + phi_w) "
            f"for phi = {float(phi):g}, phi_w = {float(phi_w):g} deg"))
    if 2 * phi + phi_w >= 90:  # tested on the inputs, exact on the boundary where alpha = beta = phi
        return CyclicSolution(**none, reason=(
            f"no cyclic solution for 2 phi + phi_w = {float(2 * phi + phi_w):g} >= 90 deg: "
            f"alpha = {alpha:.2f} <= beta = {beta:.2f} deg, the sliding block would be infinite"))
    return CyclicSolution(alpha, beta, float(passive_force(alpha, phi, phi_w, beta)),
                          float(active_force(alpha, phi, phi_w, beta)))


def to_newtons(P, density_kg_m3, h0_m, thickness_m, gravity_m_s2: float = STANDARD_GRAVITY):
    """Convert a force in units of rho g h0^2/2 per unit thickness to newtons.

    density_kg_m3 is the bulk density (grain density times packing fraction).
    """
    for name, v in (("density_kg_m3", density_kg_m3), ("h0_m", h0_m),
                    ("thickness_m", thickness_m), ("gravity_m_s2", gravity_m_s2)):
        arr = np.asarray(v, dtype=float)
        _check(name, arr, ~(np.isfinite(arr) & (arr > 0)), "must be a finite number > 0")
    return _scalar_or_array(np.asarray(P, dtype=float) * density_kg_m3 * gravity_m_s2
                            * np.asarray(h0_m, dtype=float) ** 2 / 2 * thickness_m)


def predict(phi_deg: float, phi_w_deg: float, beta_deg: float = 0.0) -> dict:
    """The prediction as a JSON-ready dict (None where the cyclic solution does not exist)."""
    alpha_p, p_p = passive_limit(phi_deg, phi_w_deg, beta_deg)
    alpha_a, p_a = active_limit(phi_deg, phi_w_deg, beta_deg)
    cyc = cyclic_solution(phi_deg, phi_w_deg)
    return {
        "phi_deg": phi_deg, "phi_w_deg": phi_w_deg, "beta_deg": beta_deg,
        "alpha_passive_deg": float(alpha_p), "P_passive": float(p_p),
        "alpha_active_deg": float(alpha_a), "P_active": float(p_a),
        "beta_cyclic_deg": cyc.beta_deg, "alpha_cyclic_deg": cyc.alpha_deg,
        "P_passive_cyclic": cyc.P_passive, "P_active_cyclic": cyc.P_active,
        "cyclic_reason": cyc.reason,
    }


def wedge_reach(alpha_deg, beta_deg, h0_m):
    """Horizontal distance (m) from the wall's face at which the failure plane z = x tan(alpha)
    through the wall's foot meets the free surface z = h0 + x tan(beta): h0 / (tan alpha - tan beta).
    """
    beta = _as_deg("beta_deg", beta_deg)
    _check("beta_deg", beta, np.abs(beta) >= 90, "must lie within (-90, 90) degrees")
    alpha = _alpha(alpha_deg, beta)
    h0 = np.asarray(h0_m, dtype=float)
    _check("h0_m", h0, ~(np.isfinite(h0) & (h0 > 0)), "must be a finite height > 0 in m")
    a, b = np.radians(np.broadcast_arrays(alpha, beta))
    return _scalar_or_array(h0 / (np.tan(a) - np.tan(b)))


@dataclass(frozen=True)
class BoxCheck:
    """Whether a box of length `length_m` holds the cyclic wedge; the numbers are None (and
    `reason` says why) when (phi, phi_w) has no cyclic solution."""
    holds: bool | None
    length_m: float
    length_needed_m: float | None  # the wall's pushed face (the stroke) plus the wedge's reach
    alpha_deg: float | None
    beta_deg: float | None
    reason: str | None = None


def box_holds_cyclic_wedge(length_m: float, h0_m: float, phi_deg: float, phi_w_deg: float,
                           stroke_m: float = 0.0) -> BoxCheck:
    """Does the failure plane at alpha_cyclic meet the surface at beta_cyclic before the far wall?

    The wall's face is at x = stroke_m at the pushed extreme, so the box needs
    stroke_m + wedge_reach(alpha_cyclic, beta_cyclic, h0_m) from the wall's rest position.
    """
    for name, v in (("length_m", length_m), ("h0_m", h0_m)):
        _check(name, v, not (np.isfinite(v) and v > 0), "must be a finite length > 0 in m")
    _check("stroke_m", stroke_m, not (np.isfinite(stroke_m) and stroke_m >= 0), "must be a finite length >= 0 in m")
    sol = cyclic_solution(phi_deg, phi_w_deg)
    if sol.alpha_deg is None:
        return BoxCheck(None, float(length_m), None, None, None, sol.reason)
    need = float(stroke_m + wedge_reach(sol.alpha_deg, sol.beta_deg, h0_m))
    return BoxCheck(bool(need <= length_m), float(length_m), need, sol.alpha_deg, sol.beta_deg)
