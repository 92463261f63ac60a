"""Figures of the coarse-grained stress (`analysis.stress_stage.StressMaps`): maps of sigma_zz,
the deviator and the mobilised friction at the last pushed and pulled-back extremes with
Coulomb's failure planes through the foot of the wall, and the force chains of the same frames.

`STRESS_FIGURES` maps file names to makers of a `compute.Analysis` whose `stress` is set;
`analysis.views.figures.write_figures` writes them with the other figures. x runs from the wall
(on the left) into the pile, z up; lengths in m, stress in Pa, angles in degrees.
"""
from __future__ import annotations

import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

WALL_COLOR = "0.25"


def extreme_frames(result) -> list[tuple[str, int]]:
    """(name, index into stress.frames) of the last pushed and the last pulled-back frame with
    contacts, those that exist: ("pushed", i), ("pulled back", j)."""
    k = result.frames_per_cycle
    frames = list(result.stress.frames)
    out = []
    for name, phase in (("pushed", k // 2 if k % 2 == 0 else None), ("pulled back", 0)):
        rows = [i for i, f in enumerate(frames) if phase is not None and f % k == phase]
        if rows:
            out.append((name, rows[-1]))
    return out


def coulomb_planes(theory: dict | None, name: str) -> list[tuple[str, float]]:
    """(label, alpha in degrees) of the Coulomb failure planes to draw at an extreme: passive on
    the push, active on the pull, for a flat surface and in the cyclic state."""
    if not theory or "error" in theory:
        return []
    kind = "passive" if name == "pushed" else "active"
    planes = [(f"Coulomb {kind}, flat surface", theory.get(f"alpha_{kind}_deg"))]
    planes.append(("Coulomb cyclic", theory.get("alpha_cyclic_deg")))
    return [(label, float(a)) for label, a in planes if a is not None and np.isfinite(a)]


def _wall(result, frame: int) -> float:
    return 0.0 if result.wall_x is None else float(result.wall_x[frame])


def _draw_planes(ax, result, name, frame, top):
    x0 = _wall(result, frame)
    for (label, alpha), ls in zip(coulomb_planes(result.theory, name), ("--", ":")):
        run = top / np.tan(np.radians(alpha))
        ax.plot([x0, x0 + run], [0, top], color="w", lw=1.6, ls=ls, zorder=5)
        ax.plot([x0, x0 + run], [0, top], color="k", lw=0.9, ls=ls, zorder=6,
                label=f"{label}: alpha = {alpha:.1f}°")


def _frame_decor(ax, result, frame, s):
    d = 2 * s.cell_m  # the cells are half a diameter by default; only a drawing size
    top = float(s.z[-1])
    ax.add_patch(Rectangle((_wall(result, frame) - d, 0), d, top, color=WALL_COLOR, zorder=4))
    ax.set(xlim=(float(s.x[0]), float(s.x[-1])), ylim=(0, top), aspect="equal")


def stress_maps_figure(result) -> Figure | None:
    """sigma_zz, the deviator (s1 - s2) / 2 and phi_mob at the last pushed and pulled-back
    frames (columns), cells below the density threshold blank; the failure region (phi_mob >=
    phi) outlined and Coulomb's planes drawn through the foot of the wall."""
    s = result.stress
    extremes = extreme_frames(result) if s is not None else []
    if not extremes:
        return None
    dense = s.density >= s.min_density_kg_m3
    rows = (("sigma_zz", "sigma_zz (Pa)", "viridis"), ("deviator", "deviator (s1 - s2)/2 (Pa)", "magma"),
            ("phi_mob", "phi_mob (deg)", "coolwarm"))
    fig = Figure(figsize=(5.2 * len(extremes), 7.8), layout="constrained")
    axes = np.atleast_2d(fig.subplots(3, len(extremes), sharex=True, sharey=True, squeeze=False))
    for r, (name, label, cmap) in enumerate(rows):
        values = getattr(s, name)
        picked = np.concatenate([values[i][dense[i]] for _, i in extremes])
        top = float(np.nanpercentile(picked, 99)) if picked.size else 1.0
        vmax = max(top, s.phi_deg or 0.0) if name == "phi_mob" else top
        for c, (extreme, i) in enumerate(extremes):
            ax = axes[r, c]
            frame = int(s.frames[i])
            shown = np.ma.masked_where(~dense[i] | ~np.isfinite(values[i]), values[i])
            mesh = ax.pcolormesh(s.x, s.z, shown, cmap=cmap, vmin=0, vmax=vmax, shading="nearest", zorder=1)
            if name == "phi_mob" and s.failure is not None and s.failure[i].any():
                ax.contour(s.x, s.z, s.failure[i].astype(float), levels=[0.5], colors="k", linewidths=0.8,
                           zorder=3)
            _frame_decor(ax, result, frame, s)
            _draw_planes(ax, result, extreme, frame, float(s.z[-1]))
            if r == 0:
                ax.set_title(f"{extreme} (frame {frame})", fontsize=9, loc="left")
            if r == 2:
                ax.set_xlabel("x (m)")
            if c == 0:
                ax.set_ylabel("z (m)")
            if r == 2 and ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=6.5, loc="upper right")
        fig.colorbar(mesh, ax=axes[r, :].tolist(), label=label, shrink=0.9)
    phi = f"; outline: phi_mob >= phi = {s.phi_deg:g}°" if s.phi_deg is not None else ""
    fig.suptitle(f"coarse-grained stress, kernel width {s.width_m * 1e3:.2g} mm{phi}", fontsize=9)
    return fig


def draw_force_chains(ax, chains, wall_x: float | None = None, fn_scale_N: float | None = None,
                      cmap: str = "inferno_r"):
    """Segments between contacting grain centres (a `stress_stage.chain_segments` table), width
    and colour by the normal force; fn_scale_N is the force drawn 3 points wide (default the
    95th percentile). Returns the LineCollection (for a colour bar)."""
    fn = chains["fn_N"].to_numpy()
    scale = fn_scale_N if fn_scale_N else (float(np.percentile(fn, 95)) if len(fn) else 1.0)
    segments = np.stack([chains[["x_i", "z_i"]].to_numpy(), chains[["x_j", "z_j"]].to_numpy()], axis=1)
    lines = LineCollection(segments, linewidths=0.2 + 3.0 * fn / scale, cmap=cmap, zorder=2)
    lines.set_array(fn)
    lines.set_clim(0, scale)
    ax.add_collection(lines)
    if wall_x is not None:
        top = float(np.max(segments[..., 1])) if len(segments) else 0.0
        ax.axvline(wall_x, color=WALL_COLOR, lw=2)
        ax.set_ylim(0, top * 1.05 if top > 0 else None)
    ax.autoscale_view()
    ax.set_aspect("equal")
    return lines


def force_chains_figure(result) -> Figure | None:
    """The contact network at the last pushed and pulled-back frames: a segment between the
    centres of each pair of grains in contact, wider and darker for a larger normal force."""
    s = result.stress
    extremes = [(name, int(s.frames[i])) for name, i in extreme_frames(result)] if s is not None else []
    extremes = [(name, f) for name, f in extremes if f in s.chains]
    if not extremes:
        return None
    scale = float(np.percentile(np.concatenate([s.chains[f]["fn_N"].to_numpy() for _, f in extremes]), 95))
    fig = Figure(figsize=(9, 3.4 * len(extremes)), layout="constrained")
    axes = np.atleast_1d(fig.subplots(len(extremes), 1, sharex=True))
    for ax, (name, frame) in zip(axes, extremes):
        lines = draw_force_chains(ax, s.chains[frame], _wall(result, frame), scale)
        _draw_planes(ax, result, name, frame, float(s.z[-1]))
        ax.set(xlim=(float(s.x[0]), float(s.x[-1])), ylabel="z (m)")
        ax.set_title(f"force chains, {name} (frame {frame}, {len(s.chains[frame])} contacts)", fontsize=9,
                     loc="left")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=6.5, loc="upper right")
    axes[-1].set_xlabel("x (m)")
    fig.colorbar(lines, ax=axes.tolist(), label="normal force (N)", shrink=0.9)
    return fig


STRESS_FIGURES = {"stress_maps.png": stress_maps_figure, "force_chains.png": force_chains_figure}
