"""Figures of a reproduction (docs/reproduction.md): the slope approached from several starts,
the hardening of the passive force against Coulomb, mean-flow speed maps (paper Fig. 15), the
scaling of convection and diffusion, and where the flow goes (localised or bulk).

Inputs are the tables of `analysis.reports.measurements`; every function returns a matplotlib Figure.
The wall is on the left (x from the wall into the pile), z up; lengths in mm on the axes.
"""
from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure
from scipy import stats

from .figures import _arrows, draw_packing

MM = 1e3


def slope_starts_figure(series: dict, beta_cyclic_deg, steady_from: dict) -> Figure:
    """beta per cycle, ensemble mean +/- SD, one curve per start.

    series: label -> DataFrame (index cycle, one column per run) of beta_deg at phase 0.
    steady_from: label -> first cycle of the steady window (drawn as a tick)."""
    fig = Figure(figsize=(7.5, 4.2), layout="constrained")
    ax = fig.subplots()
    for k, (label, table) in enumerate(series.items()):
        mean, sd = table.mean(axis=1), table.std(axis=1, ddof=1)
        ax.plot(mean.index, mean, "o-", color=f"C{k}", ms=3, label=f"{label} ({table.shape[1]} runs)")
        ax.fill_between(mean.index, mean - sd, mean + sd, color=f"C{k}", alpha=0.2)
    if beta_cyclic_deg is not None:
        ax.axhline(beta_cyclic_deg, color="k", ls="--", lw=1,
                   label=f"Coulomb beta_cyclic = {beta_cyclic_deg:.1f} deg")
    start = min(steady_from.values()) if steady_from else None
    if start is not None:
        ax.axvspan(start, ax.get_xlim()[1], color="0.9", zorder=0, label="steady window")
    ax.set_xlabel("cycle")
    ax.set_ylabel("free-surface slope beta near the wall (deg)")
    ax.legend(fontsize=8)
    return fig


def hardening_figure(points, curve_beta_deg, curve_P, flat_theory: dict) -> Figure:
    """Peak push force per cycle against the slope of that cycle, with Coulomb's passive force
    P_passive(beta) for the calibrated angles (the hardening of Table 1).

    points: DataFrame with beta_deg, P_max_rel and label (one colour per label)."""
    fig = Figure(figsize=(7.5, 4.4), layout="constrained")
    ax = fig.subplots()
    for k, (label, g) in enumerate(points.groupby("label", sort=False)):
        ax.plot(g["beta_deg"], g["P_max_rel"], "o", ms=3, alpha=0.6, color=f"C{k}", label=label)
    ax.plot(curve_beta_deg, curve_P, "k-", lw=1.2,
            label=f"Coulomb passive, phi = {flat_theory['phi_deg']:.1f}, phi_w = {flat_theory['phi_w_deg']:.1f} deg")
    if flat_theory.get("beta_cyclic_deg") is not None:
        ax.axvline(flat_theory["beta_cyclic_deg"], color="k", ls="--", lw=0.8)
    ax.set_yscale("log")
    ax.set_xlabel("slope beta of the cycle (deg)")
    ax.set_ylabel("peak push force P_max / (rho g h0^2/2 L)")
    ax.legend(fontsize=7)
    return fig


def speed_map_figure(panels: list) -> Figure:
    """Mean-flow speed |u| per cycle (colour) and direction (arrows) over the packing, one
    panel per (title, Analysis of the steady window) (paper Fig. 15)."""
    fig = Figure(figsize=(8.5, 3.4 * len(panels)), layout="constrained")
    axes = np.atleast_1d(fig.subplots(len(panels), 1, sharex=True))
    for ax, (title, res) in zip(axes, panels):
        fld = res.field
        speed = np.hypot(fld.u, fld.w)
        wall = res.wall_x[-1] if res.wall_x is not None else 0.0
        draw_packing(ax, res.positions_last, res.radius, wall, alpha=0.35)
        mesh = ax.pcolormesh(fld.x_edges, fld.z_edges, np.ma.masked_invalid(speed.T) * MM,
                             cmap="viridis", alpha=0.75, zorder=3, shading="flat")
        top = float(np.nanpercentile(speed, 95)) if np.isfinite(speed).any() else 0.0
        _arrows(ax, fld, top, color="w")
        fig.colorbar(mesh, ax=ax, label="|mean displacement| (mm/cycle)", shrink=0.9)
        ax.set_title(title, fontsize=9, loc="left")
    return fig


SCALED = {"speed": ("mean convection speed (mm/cycle)", MM),
          "roll_flux": ("roll flux max psi (mm^2/cycle)", MM**2)}


def scaling_figure(sweep, fits: dict, runs, d_fit: dict) -> Figure:
    """One panel per scaled quantity (`SCALED`: speed, roll flux) against the stroke, ensemble
    mean +/- Student-t 95% with the fitted power law and x^1, x^2 guides; last panel D_xx against the
    convection speed, one point per run.

    sweep: DataFrame with amplitude_m and, per quantity q of `fits`, q and q_ci (t 95% half-width); runs:
    DataFrame with speed, D_xx, D_xx_err, amplitude_m."""
    fig = Figure(figsize=(4.6 * (len(fits) + 1), 4.2), layout="constrained")
    axes = fig.subplots(1, len(fits) + 1)
    x = sweep["amplitude_m"].to_numpy()
    xs = np.geomspace(x.min(), x.max(), 20)
    mid = np.sqrt(x.min() * x.max())
    for a, (q, fit) in zip(axes, fits.items()):
        label, unit = SCALED[q]
        y = sweep[q].to_numpy()
        a.errorbar(x * MM, y * unit, yerr=sweep[q + "_ci"] * unit, fmt="o", capsize=3,
                   label="simulation (mean +/- t 95%)")
        if np.isfinite(fit["exponent"]):
            a.plot(xs * MM, fit["prefactor"] * xs ** fit["exponent"] * unit, "C0-", lw=1,
                   label=f"fit: x^{fit['exponent']:.2f} +/- {fit['exponent_err']:.2f}")
        ref = np.exp(np.interp(np.log(mid), np.log(x), np.log(np.clip(y, 1e-300, None))))
        for n, style in ((1, ":"), (2, "--")):
            a.plot(xs * MM, ref * (xs / mid) ** n * unit, "k" + style, lw=0.8, label=f"x^{n}")
        a.set_xscale("log"), a.set_yscale("log")
        a.set_xlabel("stroke x0 (mm)"), a.set_ylabel(label)
        a.legend(fontsize=7)
    b = axes[-1]
    ok = np.isfinite(runs["D_xx"]) & (runs["D_xx"] > 0) & (runs["speed"] > 0)
    sc = b.scatter(runs["speed"][ok] * MM, runs["D_xx"][ok] * MM**2, c=runs["amplitude_m"][ok] * MM,
                   cmap="plasma", zorder=3)
    b.errorbar(runs["speed"][ok] * MM, runs["D_xx"][ok] * MM**2, yerr=runs["D_xx_err"][ok] * MM**2,
               fmt="none", ecolor="0.6", zorder=2)
    fig.colorbar(sc, ax=b, label="stroke x0 (mm)")
    if np.isfinite(d_fit["exponent"]) and ok.any():
        v = np.geomspace(runs["speed"][ok].min(), runs["speed"][ok].max(), 20)
        b.plot(v * MM, d_fit["prefactor"] * v ** d_fit["exponent"] * MM**2, "k-", lw=1,
               label=f"D ~ v^{d_fit['exponent']:.2f} +/- {d_fit['exponent_err']:.2f}")
        b.legend(fontsize=7)
    b.set_xscale("log"), b.set_yscale("log")
    b.set_xlabel("mean convection speed (mm/cycle)"), b.set_ylabel("D_xx (mm^2/cycle)")
    return fig


def regions_figure(table, regions=("wall", "surface", "bulk")) -> Figure:
    """Share of the mean flow per region (mean +/- Student-t 95%), one group of bars per setting.

    table: DataFrame indexed by setting label with share_<region> and share_<region>_ci."""
    fig = Figure(figsize=(7.5, 3.8), layout="constrained")
    ax = fig.subplots()
    width = 0.8 / len(regions)
    pos = np.arange(len(table))
    for k, r in enumerate(regions):
        ax.bar(pos + (k - (len(regions) - 1) / 2) * width, table[f"share_{r}"], width,
               yerr=table[f"share_{r}_ci"], capsize=3, label=r)
    ax.set_xticks(pos, table.index, fontsize=8)
    ax.set_ylabel("share of the summed mean-flow speed")
    ax.legend(fontsize=8, title="region")
    return fig


def edge_figure(points, trend, intervals: dict) -> Figure:
    """Each run's bulk shares against its setting's 2 phi + phi_w, one panel per observable of
    `trend` (rows: observable, name, per_10_deg, intercept) that is a share, the fitted line, each
    setting's mean with the 95% interval of its 2 phi + phi_w (`intervals`: setting -> half-width,
    deg) and the domain's edge at 90 deg.

    points: one row a run, with setting, edge_deg and the observables' columns."""
    shares = trend[trend["observable"].isin(["bulk_flux_share", "share_bulk"])]
    fig = Figure(figsize=(4.2 * max(len(shares), 1), 3.6), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, max(len(shares), 1), sharex=True))
    for ax, row in zip(axes, shares.itertuples()):
        for k, (setting, g) in enumerate(points.groupby("setting", sort=False)):
            colour = f"C{k}"
            ax.plot(g["edge_deg"], g[row.observable], "o", color=colour, alpha=0.5, ms=4)
            ax.errorbar(g["edge_deg"].mean(), g[row.observable].mean(), xerr=intervals.get(setting, np.nan),
                        fmt="s", color=colour, capsize=3, ms=6, label=setting)
        x = np.linspace(points["edge_deg"].min(), points["edge_deg"].max(), 2)
        ax.plot(x, row.intercept + row.per_10_deg / 10 * x, "k-", lw=1)
        ax.axvline(90.0, color="0.4", ls="--", lw=1)
        ax.set_xlabel("2 phi + phi_w (deg)")
        ax.set_ylabel(row.name)
    axes[0].legend(fontsize=6, loc="best")
    return fig


ALTERNATIVE_STYLES = {"beta_cyclic": ("C3", "_"), "phi (force ratio)": ("C0", "_"), "phi (joint fit)": ("C2", "_"),
                      "vibrated repose angle": ("C4", "_")}


def slope_alternatives_figure(groups) -> Figure:
    """Steady slopes per group (runs as dots, mean +/- Student-t 95% as a square) beside the
    alternatives they are tested against (value +/- standard uncertainty, one colour each).

    groups: list of (label, slopes in deg, {alternative: (deg, sd)})."""
    fig = Figure(figsize=(max(6.0, 1.4 * len(groups)), 4.0), layout="constrained")
    ax = fig.subplots()
    shown = set()
    for k, (label, values, alternatives) in enumerate(groups):
        v = np.asarray(values, dtype=float)
        ax.plot(np.full(v.size, k - 0.12), v, "o", color="0.5", alpha=0.5, ms=4)
        half = stats.t.ppf(0.975, v.size - 1) * v.std(ddof=1) / np.sqrt(v.size) if v.size > 1 else np.nan
        ax.errorbar(k - 0.12, v.mean(), yerr=half, fmt="s", color="k", capsize=3, ms=6,
                    label="steady slope" if k == 0 else None)
        for j, (name, (value, sd)) in enumerate(alternatives.items()):
            colour, _ = ALTERNATIVE_STYLES.get(name, ("C7", "_"))
            ax.errorbar(k + 0.05 + 0.07 * j, value, yerr=sd if np.isfinite(sd) else None, fmt="D", ms=4,
                        color=colour, capsize=2, label=None if name in shown else name)
            shown.add(name)
    ax.set_xticks(range(len(groups)), [g[0] for g in groups], fontsize=7)
    ax.set_ylabel("slope (deg)")
    ax.legend(fontsize=7, loc="upper left")
    return fig
