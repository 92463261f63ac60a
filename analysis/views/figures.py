"""PNG figures of a run's analysis (paper Figs. 12-16): the mean flow with its stream lines over
the packing, tracks of chosen grains, the push and pull displacement fields, the MSD against lag
with its fitted lines, and the free-surface slope, failure angle and wall force against cycle
with the Coulomb prediction drawn in where it exists.

`write_figures(result, directory)` takes the `analysis.compute.Analysis` of `compute`. The x axis
runs from the wall into the pile (the wall on the left; the data are never mirrored), z is up;
lengths in m.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.collections import PatchCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle

from ..io.atomic import atomic_path
from ..physics.convection import MeanField

DPI = 130
GRAIN_FACE, GRAIN_EDGE = "0.88", "0.6"
WALL_COLOR = "0.25"
REGION_COLORS = {"all": "k", "wall": "C3", "surface": "C2", "bulk": "C0"}
FILES = ("flow.png", "tracks.png", "push_pull.png", "msd.png", "slope_force.png")


def write_figures(result, directory) -> list[Path]:
    """Write the figures into `directory` (created if needed); return their paths."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    makers = {"flow.png": flow_figure, "tracks.png": tracks_figure,
              "push_pull.png": push_pull_figure, "msd.png": msd_figure,
              "slope_force.png": slope_force_figure}
    if getattr(result, "stress", None) is not None:  # a run with contacts
        from .stress import STRESS_FIGURES

        makers.update(STRESS_FIGURES)
    paths = []
    for name, make in makers.items():
        fig = make(result)
        if fig is None:
            continue
        with atomic_path(directory / name) as tmp:
            fig.savefig(tmp, dpi=DPI)
        paths.append(directory / name)
    return paths


# ---------------------------------------------------------------------------------------------
# the packing

def draw_packing(ax, positions, radius, wall_x, alpha=1.0):
    """Grains as circles of their radius at one frame, the wall as a bar left of its face at
    `wall_x` (m), the floor at z = 0; sets equal axes around the pile."""
    ok = np.isfinite(positions).all(axis=1)
    xz, r = positions[ok][:, [0, 2]], radius[ok]
    ax.add_collection(PatchCollection([Circle(c, s) for c, s in zip(xz, r)],
                                      facecolor=GRAIN_FACE, edgecolor=GRAIN_EDGE,
                                      linewidth=0.3, alpha=alpha, zorder=1))
    d = 2 * float(np.median(r))
    top = float(np.max(xz[:, 1] + r)) + 2 * d
    right = float(np.max(xz[:, 0] + r)) + d
    if wall_x is not None:
        ax.add_patch(Rectangle((wall_x - 0.8 * d, 0), 0.8 * d, top, color=WALL_COLOR, zorder=3))
    left = (wall_x if wall_x is not None else 0.0) - 1.2 * d
    ax.plot([left, right], [0, 0], color=WALL_COLOR, lw=1.5, zorder=3)
    ax.set(xlim=(left, right), ylim=(-0.5 * d, top), aspect="equal", xlabel="x (m)",
           ylabel="z (m)")


def _arrows(ax, fld: MeanField, scale_to, color="C3", label=None):
    """Quiver of a mean field; arrows of length `scale_to` (m per cycle) span 1.5 cells."""
    x, z = np.meshgrid(fld.x, fld.z, indexing="ij")
    ok = np.isfinite(fld.u) & np.isfinite(fld.w)
    cell = fld.x_edges[1] - fld.x_edges[0]
    if not ok.any() or not scale_to > 0:
        return None
    return ax.quiver(x[ok], z[ok], fld.u[ok], fld.w[ok], color=color, angles="xy",
                     scale_units="xy", scale=scale_to / (1.5 * cell), width=0.004, zorder=4,
                     label=label)


def _last_wall(result):
    return None if result.wall_x is None else float(result.wall_x[-1])


# ---------------------------------------------------------------------------------------------
# figures

def flow_figure(result) -> Figure:
    """Mean displacement per cycle (arrows) and stream lines (contours of psi) over the packing
    at the last frame (paper Figs. 12, 13, 15)."""
    fld, psi = result.field, result.psi
    fig = Figure(figsize=(9, 4.6), layout="constrained")
    ax = fig.subplots()
    draw_packing(ax, result.positions_last, result.radius, _last_wall(result), alpha=0.8)
    speed = np.hypot(fld.u, fld.w)
    top = float(np.nanpercentile(speed, 95)) if np.isfinite(speed).any() else 0.0
    finite = np.isfinite(psi)
    if finite.sum() > 3 and np.nanmax(np.abs(psi)) > 0:
        x, z = np.meshgrid(fld.x, fld.z, indexing="ij")
        lim = float(np.nanmax(np.abs(psi)))
        levels = np.linspace(-lim, lim, 17)
        levels = levels[np.abs(levels) > 1e-9 * lim]
        ax.contour(x, z, np.ma.masked_invalid(psi), levels=levels, cmap="coolwarm",
                   linewidths=0.9, zorder=2)
    q = _arrows(ax, fld, top, color="k")
    if q is not None:
        ax.quiverkey(q, 0.86, 1.03, top, f"{top * 1e3:.2g} mm/cycle", labelpos="E",
                     coordinates="axes")
    ratio = result.metrics.get("divergence_ratio")
    title = f"mean displacement per cycle ({result.n_cycles} cycles), stream lines"
    if ratio is not None:
        title += f"; divergence ratio {ratio:.2f}"
    ax.set_title(title, fontsize=9, loc="left")
    return fig


def tracks_figure(result) -> Figure:
    """Tracks of the chosen grains: at the pulled-back extreme of every cycle (thick, paper
    Fig. 13) and through both extremes (thin: each push and pull stroke, Fig. 16)."""
    fig = Figure(figsize=(9, 4.6), layout="constrained")
    ax = fig.subplots()
    draw_packing(ax, result.positions_last, result.radius, _last_wall(result), alpha=0.45)
    t = result.tracks
    for k, (grain, track) in enumerate(t.groupby("grain", sort=False)):
        color = f"C{k % 10}"
        strobe = track[track["phase_rad"] == 0]
        ax.plot(track["x_m"], track["z_m"], color=color, lw=0.6, alpha=0.7, zorder=4)
        label = f"id {int(track['id'].iloc[0])}" if "id" in track else f"grain {grain}"
        ax.plot(strobe["x_m"], strobe["z_m"], "o-", color=color, ms=3, lw=1.6, zorder=5,
                label=label)
        ax.plot(strobe["x_m"].iloc[0], strobe["z_m"].iloc[0], "s", color=color, ms=6, mfc="w",
                zorder=6)
    ax.legend(fontsize=7, loc="upper right", ncol=2)
    ax.set_title("tracks: squares at the start; dots at phase 0 of every cycle; thin lines "
                 "through both extremes", fontsize=9, loc="left")
    return fig


def push_pull_figure(result) -> Figure | None:
    """Mean displacement over the push and over the pull half cycles (paper Fig. 16)."""
    if result.push is None or result.pull is None:
        return None
    fig = Figure(figsize=(9, 6.6), layout="constrained")
    axes = fig.subplots(2, 1, sharex=True)
    speeds = np.concatenate([np.hypot(f.u, f.w).ravel() for f in (result.push, result.pull)])
    top = float(np.nanpercentile(speeds, 95)) if np.isfinite(speeds).any() else 0.0
    for ax, fld, name, color in ((axes[0], result.push, "push (phase 0 to pi, wall toward +x)",
                                  "C3"),
                                 (axes[1], result.pull, "pull (phase pi to 2 pi, wall back)",
                                  "C0")):
        draw_packing(ax, result.positions_last, result.radius, _last_wall(result), alpha=0.6)
        q = _arrows(ax, fld, top, color=color)
        if q is not None:
            ax.quiverkey(q, 0.86, 1.04, top, f"{top * 1e3:.2g} mm", labelpos="E",
                         coordinates="axes")
        ax.set_title(f"mean displacement over the {name}", fontsize=9, loc="left")
    return fig


def msd_figure(result) -> Figure | None:
    """MSD of the fluctuations about the mean flow against lag, per region, with the fitted
    lines 2 D lag + c."""
    if result.msd is None:
        return None
    fig = Figure(figsize=(9, 3.8), layout="constrained")
    axes = fig.subplots(1, 2)
    regions = list(result.D.index)
    for ax, comp, label in ((axes[0], "xx", "x"), (axes[1], "zz", "z")):
        for region in regions:
            curve = result.msd.loc[region][f"msd_{comp}"]
            row = result.D.loc[region]
            color = REGION_COLORS.get(region, "0.5")
            lag = curve.index.to_numpy(float)
            d = row[f"D_{comp}"]
            ax.plot(lag, curve.to_numpy(), "o", color=color, ms=4,
                    label=f"{region} ({int(row['n_grains'])}): D = {d:.3g} "
                          f"± {row[f'D_{comp}_err']:.1g} m²/cycle")
            fit = np.linspace(0, lag[-1], 50)
            ax.plot(fit, 2 * d * fit + row[f"intercept_{comp}"], "-", color=color, lw=1)
        ax.set(xlabel="lag (cycles)", ylabel="MSD about the mean flow (m²)",
               title=f"{label} component", xlim=(0, None), ylim=(0, None))
        ax.legend(fontsize=7)
    return fig


def slope_force_figure(result) -> Figure:
    """Free-surface slope, failure angles and wall force against cycle, the theory drawn in."""
    fig = Figure(figsize=(13, 4.0), layout="constrained")
    ax_b, ax_a, ax_p = fig.subplots(1, 3)
    theory = result.theory if result.theory and "error" not in result.theory else None
    m = result.metrics

    s = result.surface
    cycle_pos = s["cycle"] + s["phase_rad"] / (2 * np.pi)
    for phase, name, marker in ((0.0, "pulled back", "o"), (np.pi, "pushed", "^")):
        rows = np.isclose(s["phase_rad"], phase)
        if rows.any():
            ax_b.errorbar(cycle_pos[rows], s["beta_deg"][rows], yerr=s["beta_err_deg"][rows],
                          fmt=marker + "-", ms=4, lw=1, capsize=2, label=name)
    if theory is not None:
        if theory.get("beta_cyclic_deg") is not None:
            ax_b.axhline(theory["beta_cyclic_deg"], color="k", ls="--", lw=1,
                         label=f"beta_cyclic = {theory['beta_cyclic_deg']:.1f}°")
        ax_b.axhline(theory["phi_deg"], color="0.5", ls=":", lw=1,
                     label=f"phi = {theory['phi_deg']:g}°")
    packing = getattr(result, "packing", None)
    if packing is not None:
        ax_o = ax_b.twinx()
        ax_o.plot(packing["cycle"] + packing["phase_rad"] / (2 * np.pi), packing["psi6_mean"],
                  color="0.6", lw=1)
        ax_o.set(ylabel="mean |psi6| (grey)", ylim=(0, 1))
    window = m.get("slope_window_m") or [np.nan, np.nan]
    ax_b.set(xlabel="cycle", ylabel="beta (deg)",
             title=f"surface slope, fit {window[0] * 1e3:.0f}-{window[1] * 1e3:.0f} mm "
                   "from the wall")
    ax_b.legend(fontsize=7)

    if result.failure is not None:
        f = result.failure
        for half, marker, color in (("push", "^", "C3"), ("pull", "v", "C0")):
            rows = f[f["half"] == half]
            offset = 0.25 if half == "push" else 0.75
            ax_a.plot(rows["cycle"] + offset, rows["alpha_deg"], marker + "-", color=color,
                      ms=4, lw=1, label=f"{half}")
            if "alpha_strain_deg" in rows:
                ax_a.plot(rows["cycle"] + offset, rows["alpha_strain_deg"], marker, color=color,
                          mfc="none", ms=5, label=f"{half}, from the shear strain")
    if theory is not None:
        for key, name, ls in (("alpha_cyclic_deg", "cyclic", "--"),
                              ("alpha_passive_deg", "passive, beta=0", ":"),
                              ("alpha_active_deg", "active, beta=0", "-.")):
            if theory.get(key) is not None:
                ax_a.axhline(theory[key], color="k", ls=ls, lw=1,
                             label=f"{name}: {theory[key]:.1f}°")
    ax_a.set(xlabel="cycle", ylabel="alpha (deg)", title="failure angle per half cycle",
             ylim=(0, 90))
    ax_a.legend(fontsize=7)

    if result.force is not None:
        p = result.force[result.force["complete"]]
        for column, name, style in (("P_max_rel", "max", "^-"), ("P_pushed_rel", "pushed", "o-"),
                                    ("P_pulled_rel", "pulled back", "s-"),
                                    ("P_min_rel", "min", "v-")):
            values = p[column].where(p[column] > 0)
            ax_p.plot(p.index, values, style, ms=4, lw=1, label=name)
        if theory is not None:
            for key, name, color, ls in (("P_passive_cyclic", "passive, cyclic", "C3", "--"),
                                         ("P_active_cyclic", "active, cyclic", "C0", "--"),
                                         ("P_passive", "passive, beta=0", "C3", ":"),
                                         ("P_active", "active, beta=0", "C0", ":")):
                if theory.get(key) is not None:
                    ax_p.axhline(theory[key], color=color, ls=ls, lw=1,
                                 label=f"{name}: {theory[key]:.2f}")
        unit = m.get("force_unit_N")
        ax_p.set(yscale="log", xlabel="cycle", ylabel="P / (rho g h0² L / 2)",
                 title="wall force" + (f" (unit {unit * 1e3:.3g} mN, last cycle)"
                                       if unit else ""))
        ax_p.legend(fontsize=6.5, ncol=2)
    else:
        ax_p.set_axis_off()
        ax_p.text(0.5, 0.5, "no wall force series", ha="center", transform=ax_p.transAxes)
    return fig
