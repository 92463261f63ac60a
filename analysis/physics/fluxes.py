"""Where the roll's flux goes: the flux per cycle carried along the three boundaries the paper
names (up the shear band, down the free surface, down the wall) against the flux crossing the
whole section, counted from the grains' displacements per cycle.

The roll fills the wedge bounded by the wall (x = 0), the shear band (z = x tan alpha, through
the foot of the wall) and the free surface h(x); no grain crosses that outline on average. Each
boundary gets a section, a segment from it into the roll:

- wall: horizontal, at half the height at the wall, from the wall to the band;
- surface: vertical, halfway between the wall and where the band meets the surface, from the
  surface down to the band;
- band: along the band's normal at its midpoint, from half a layer below the band's line up to
  the surface.

The flux through a segment from A to B is Q = integral of u.n ds with n the tangent turned
clockwise (the psi(B) - psi(A) of the stream function, u = dpsi/dz, w = -dpsi/dx): positive for
the paper's roll (down the wall, toward the wall along the surface, up the band). It is counted
from the samples themselves rather than from the binned field, whose cells (2.5 D) are as wide as
the layers: the samples starting within `half_width_m` of the section, each weighted by its
grain's share of the pile's area, summed per bin of `bin_m` along it (`section_profile`; a bin
half outside the free surface counts the grains it holds), and Q(s) the sum from the section's
start to s. The layer flux is
Q(layer_m), the section flux max Q(s), and their ratio the layer's share. A closed streamline of
the roll that runs along all three boundaries crosses every layer, so the streamlines that stay
within all three layers carry at most the smallest layer flux (none if a layer's grains go the
other way): `bulk_flux_share` = 1 - max(min(layer fluxes), 0) / max(section fluxes) is the share
of the circulation whose streamlines enter the bulk somewhere round the loop. Units: m^2
per cycle (of the x-z plane), as the stream function.
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd

from analysis.physics.convection import X, Z

BOUNDARIES = ("wall", "surface", "band")
SAMPLES = 201


def section_profile(start, step, weight_m2, a, b, bin_m: float, half_width_m: float) -> pd.DataFrame:
    """The flux per cycle through each bin (`bin_m` long) of the segment a -> b (points (x, z),
    m), from the samples (`start`, `step`: arrays (..., 3), m and m per cycle) starting within
    `half_width_m` of it: q = sum of weight x u.n over the bin's samples / (2 half_width_m), n the
    tangent turned clockwise. `weight_m2` (broadcast to start[..., 0]) is each sample's share of
    the pile's x-z area: its grain's area / (cycles x the pile's area fraction), so that the
    weights of a filled region add up to its area and q is a flux of the mean displacement field,
    as the stream function, while a bin half outside the pile counts only the grains in it.
    Columns s_m (bin centre), q and q_se (m^2 per cycle), count (samples)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    length = float(np.hypot(*(b - a)))
    t = (b - a) / length
    n = np.array([t[1], -t[0]])
    xz0 = start[..., [X, Z]].reshape(-1, 2) - a
    d = step[..., [X, Z]].reshape(-1, 2)
    w = np.broadcast_to(np.asarray(weight_m2, float), start.shape[:-1]).reshape(-1)
    keep = np.isfinite(xz0).all(axis=1) & np.isfinite(d).all(axis=1) & np.isfinite(w)
    along, across, flux = xz0[keep] @ t, xz0[keep] @ n, (d[keep] @ n) * w[keep]
    edges = np.arange(0.0, length + bin_m, bin_m)
    inside = (np.abs(across) <= half_width_m) & (along >= 0) & (along < edges[-1])
    k = np.floor(along[inside] / bin_m).astype(int)
    nb = len(edges) - 1
    width = 2.0 * half_width_m
    return pd.DataFrame({"s_m": 0.5 * (edges[1:] + edges[:-1]),
                         "q": np.bincount(k, flux[inside], minlength=nb) / width,
                         "q_se": np.sqrt(np.bincount(k, flux[inside] ** 2, minlength=nb)) / width,
                         "count": np.bincount(k, minlength=nb)})


def section_flux(profile: pd.DataFrame, bin_m: float, layer_m: float) -> dict:
    """From a `section_profile`, with Q(s) the flux from the section's start to s (m^2 per
    cycle): the layer flux Q(layer_m) and its standard error, the section flux max Q(s), the
    reverse flux -min Q(s), and the net flux Q at the section's end (about 0 for a section from
    one side of the outline to the other in a steady flow: a measure of how far the window is
    from one)."""
    q = np.concatenate([[0.0], np.cumsum(profile["q"].to_numpy())])
    s = np.concatenate([[0.0], profile["s_m"].to_numpy() + 0.5 * bin_m])
    var = np.concatenate([[0.0], np.cumsum(profile["q_se"].to_numpy() ** 2)])
    return {"layer": float(np.interp(layer_m, s, q)), "layer_se": float(np.sqrt(np.interp(layer_m, s, var))),
            "section": float(q.max()), "reverse": float(-q.min()), "net": float(q[-1]),
            "net_se": float(np.sqrt(var[-1]))}


def sections(surface_x_m, surface_h_m, alpha_deg: float, layer_m: float, wall_x_m: float = 0.0) -> dict:
    """The three sections {boundary: (start, end)} of a roll under the free surface profile
    h(x) (m) with a band rising at `alpha_deg` from the foot of the wall at `wall_x_m`; empty when
    the band does not meet the surface within the profile."""
    x, h = np.asarray(surface_x_m, float), np.asarray(surface_h_m, float)
    ok = np.isfinite(h)
    x, h = x[ok], h[ok]
    tan_a = math.tan(math.radians(alpha_deg))
    if x.size < 2 or not 0 < tan_a < math.inf:
        return {}
    above = h - (x - wall_x_m) * tan_a  # > 0 where the surface is above the band
    cross = np.flatnonzero((above[:-1] > 0) & (above[1:] <= 0))
    if not cross.size:
        return {}
    i = cross[0]
    x_top = float(x[i] + (x[i + 1] - x[i]) * above[i] / (above[i] - above[i + 1]))
    z_wall = 0.5 * float(np.interp(wall_x_m, x, h))
    x_mid = 0.5 * (wall_x_m + x_top)
    band_mid = np.array([x_mid, (x_mid - wall_x_m) * tan_a])
    normal = np.array([-math.sin(math.radians(alpha_deg)), math.cos(math.radians(alpha_deg))])
    # up the normal until the surface: z = h(x) along band_mid + t * normal
    t = np.linspace(0.0, float(h.max()), SAMPLES)
    pts = band_mid + t[:, None] * normal
    below = pts[:, 1] < np.interp(pts[:, 0], x, h)
    t_end = float(t[below][-1]) if below.any() else 0.0
    return {
        "wall": ((wall_x_m, z_wall), (wall_x_m + z_wall / tan_a, z_wall)),
        "surface": ((x_mid, float(np.interp(x_mid, x, h))), (x_mid, band_mid[1])),
        "band": (tuple(band_mid - 0.5 * layer_m * normal), tuple(band_mid + t_end * normal)),
    }


def boundary_fluxes(start, step, weight_m2, surface_x_m, surface_h_m, alpha_deg: float, layer_m: float,
                    bin_m: float, half_width_m: float, wall_x_m: float = 0.0) -> dict:
    """Per boundary b of `BOUNDARIES`: `flux_<b>` (layer flux, signed: < 0 where the layer's grains
    go against the paper's roll) and `flux_<b>_se`, `flux_<b>_section` (max Q) and `flux_<b>_share`
    (layer over section flux), m^2 per cycle; `flux_band_net` (+ `_se`), the net flux through the
    band's section, static zone to free surface (0 in a steady roll); and `bulk_flux_share` = 1 -
    max(min(layer fluxes), 0) / max(section fluxes) (module docstring), from the samples `start`,
    `step` (arrays (..., 3)) and their area shares `weight_m2` (`section_profile`).
    All NaN where the band angle is not known, the band does not meet the surface, or the three
    sections together carry no more flux of the paper's sense than against it (sum of max Q(s)
    <= sum of -min Q(s)): the roll turns the other way or not at all."""
    out = {f"flux_{b}{k}": math.nan for b in BOUNDARIES for k in ("", "_se", "_section", "_share")}
    out.update(flux_band_net=math.nan, flux_band_net_se=math.nan)
    out["bulk_flux_share"] = math.nan
    secs = sections(surface_x_m, surface_h_m, alpha_deg, layer_m, wall_x_m) if np.isfinite(alpha_deg) else {}
    if not secs:
        return out
    flux = {b: section_flux(section_profile(start, step, weight_m2, a, e, bin_m, half_width_m), bin_m, layer_m)
            for b, (a, e) in secs.items()}
    # one test on the three sections together, not one per section: a per-section gate would keep
    # the runs whose noise happens to favour the paper's roll at each, and bias the fluxes up
    if not sum(f["section"] for f in flux.values()) > sum(f["reverse"] for f in flux.values()):
        return out
    for b, f in flux.items():
        out.update({f"flux_{b}": f["layer"], f"flux_{b}_se": f["layer_se"], f"flux_{b}_section": f["section"],
                    f"flux_{b}_share": f["layer"] / f["section"] if f["section"] > 0 else math.nan})
    # the band's section runs from the static zone to the free surface: what crosses it net is
    # what the window is short of a steady roll
    out.update(flux_band_net=flux["band"]["net"], flux_band_net_se=flux["band"]["net_se"])
    localised = max(min(f["layer"] for f in flux.values()), 0.0)
    out["bulk_flux_share"] = float(np.clip(1.0 - localised / max(f["section"] for f in flux.values()), 0, 1))
    return out
