"""Figures 5 and 6 and Table 1 of Evesque (2005), recomputed from the wedge theory.

`write_figures(directory)` writes fig5_cyclic_slope.png, fig6_forces.png, table1.csv and
table1.md. Angles in degrees, forces in rho g h0^2/2 per unit thickness.
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.figure import Figure

from ..io.atomic import atomic_path
from ..physics import coulomb

PHI_W_FIG5_DEG = tuple(range(0, 50, 5))

# Table 1 as printed: (phi, phi_w, passive beta=0, active beta=0, beta_cyclic, passive cyclic,
# active cyclic); None where the paper leaves the cell empty.
PAPER_TABLE_1 = (
    (20, 0, 2.03, 0.49, 13, 2.79, 0.61),
    (20, 10, 2.60, 0.44, 16, 4.50, 0.62),
    (20, 30, 4.37, 0.37, 19, 16.40, 0.69),
    (30, 0, 3.00, 0.33, 27, 7.70, 0.55),
    (30, 10, 4.10, 0.30, 29, 19.00, 0.60),
    (30, 20, 5.8, 0.28, 29.5, 79.00, 0.63),
    (30, 30, 22.40, 0.17, 30, None, None),
    (40, 0, 4.61, 0.22, 40, 75.00, 0.58),
    (40, 10, 6.85, 0.20, 40, None, None),
    (40, 30, 22.00, 0.17, 40, None, None),
)
TABLE_COLUMNS = ("P_passive_beta0", "P_active_beta0", "beta_cyclic_deg",
                 "P_passive_cyclic", "P_active_cyclic")


def table_1() -> list[dict]:
    """Our Table 1 next to the paper's, one dict per (phi, phi_w) row."""
    rows = []
    for phi, phi_w, *paper in PAPER_TABLE_1:
        cyc = coulomb.cyclic_solution(phi, phi_w)
        ours = (coulomb.passive_limit(phi, phi_w)[1], coulomb.active_limit(phi, phi_w)[1],
                cyc.beta_deg, cyc.P_passive, cyc.P_active)
        row = {"phi_deg": phi, "phi_w_deg": phi_w, "alpha_cyclic_deg": cyc.alpha_deg}
        for name, mine, theirs in zip(TABLE_COLUMNS, ours, paper):
            row[name] = None if mine is None else float(mine)
            row[f"paper_{name}"] = theirs
        row["cyclic_reason"] = cyc.reason
        rows.append(row)
    return rows


def _cell(mine, theirs, digits: int) -> str:
    mine = "-" if mine is None else f"{mine:.{digits}f}"
    return f"{mine} ({'-' if theirs is None else f'{theirs:g}'})"


def write_table_1(directory: Path) -> list[Path]:
    rows = table_1()
    csv_path, md_path = directory / "table1.csv", directory / "table1.md"
    with open(csv_path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    lines = [
        "Table 1 recomputed; the paper's value in parentheses. Forces in rho g h0^2/2.",
        "",
        "| phi; phi_w (deg) | P passive, beta=0 | P active, beta=0 | beta_cyclic (deg) "
        "| alpha_cyclic (deg) | P passive, beta_cyclic | P active, beta_cyclic |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        alpha = "-" if r["alpha_cyclic_deg"] is None else f"{r['alpha_cyclic_deg']:.2f}"
        cells = [_cell(r[n], r[f"paper_{n}"], d) for n, d in zip(TABLE_COLUMNS, (3, 3, 2, 2, 3))]
        cells.insert(3, alpha)
        lines.append(f"| {r['phi_deg']}; {r['phi_w_deg']} | " + " | ".join(cells) + " |")
    lines += ["", "No cyclic solution:"]
    lines += [f"- phi = {r['phi_deg']}, phi_w = {r['phi_w_deg']}: {r['cyclic_reason']}"
              for r in rows if r["cyclic_reason"]]
    md_path.write_text("\n".join(lines) + "\n")
    return [csv_path, md_path]


def figure_5() -> Figure:
    """alpha and beta_cyclic against phi for phi_w = 0, 5, ..., 45 deg, and the excluded domain."""
    phi = np.linspace(0.25, 60, 480)
    fig = Figure(figsize=(13, 4.2), layout="constrained")
    ax_a, ax_b, ax_d = fig.subplots(1, 3)
    for k, phi_w in enumerate(PHI_W_FIG5_DEG):
        color = colormaps["viridis"](k / (len(PHI_W_FIG5_DEG) - 1))
        alpha, beta = coulomb.cyclic_root(phi, phi_w)
        valid = 2 * phi + phi_w < 90
        for ax, y in ((ax_a, alpha), (ax_b, beta)):
            ax.plot(phi[valid], y[valid], color=color, label=f"{phi_w}")
            ax.plot(phi[~valid], y[~valid], color=color, ls=":", lw=0.9)
    for ax, name in ((ax_a, r"$\alpha$ (deg)"), (ax_b, r"$\beta_{cyclic}$ (deg)")):
        ax.plot(phi, phi, "k--", lw=1, label=r"$=\varphi$")
        ax.set(xlabel=r"$\varphi$ (deg)", ylabel=name, xlim=(0, 60), ylim=(0, 60))
    ax_a.set_title(r"(a) failure angle; dotted: $\alpha < \beta$, excluded")
    ax_b.set_title(r"(b) cyclic slope; shaded: $\beta > \varphi$, unstable")
    ax_b.fill_between(phi, phi, 60, color="0.9", zorder=0)
    ax_a.legend(title=r"$\varphi_w$ (deg)", fontsize=7, ncol=2)

    f, w = np.meshgrid(np.linspace(0, 60, 241), np.linspace(0, 50, 201))
    ax_d.contourf(f, w, (2 * f + w >= 90).astype(float), levels=[0.5, 1.5], colors=["0.8"])
    ax_d.plot(np.linspace(20, 45, 2), 90 - 2 * np.linspace(20, 45, 2), "k-", lw=1)
    for phi_t, phi_w_t, *_ in PAPER_TABLE_1:
        has = coulomb.cyclic_solution(phi_t, phi_w_t).reason is None
        ax_d.plot(phi_t, phi_w_t, "o", mfc="k" if has else "w", mec="k")
    ax_d.text(49, 42, "no cyclic solution\n" r"$2\varphi+\varphi_w \geq 90°$", ha="center")
    ax_d.set(xlabel=r"$\varphi$ (deg)", ylabel=r"$\varphi_w$ (deg)", xlim=(0, 60), ylim=(-2, 50),
             title="(c) domain; dots: Table 1 pairs")
    return fig


def figure_6(phi_deg: float = 30.0, phi_w_deg: float = 10.0) -> Figure:
    """P_passive and P_active against alpha at beta = 0 and beta = beta_cyclic."""
    cyc = coulomb.cyclic_solution(phi_deg, phi_w_deg)
    betas = [0.0] + ([cyc.beta_deg] if cyc.reason is None else [])
    fig = Figure(figsize=(10, 4.2), layout="constrained")
    ax_p, ax_a = fig.subplots(1, 2)
    for beta, ls in zip(betas, ("-", "--")):
        alpha = np.linspace(max(beta, 0) + 0.2, 89.8, 900)
        label = rf"$\beta$ = {beta:.1f}°"
        ax_p.plot(alpha, coulomb.passive_force(alpha, phi_deg, phi_w_deg, beta), "C3", ls=ls, label=label)
        ax_a.plot(alpha, coulomb.active_force(alpha, phi_deg, phi_w_deg, beta), "C0", ls=ls, label=label)
        for ax, limit in ((ax_p, coulomb.passive_limit), (ax_a, coulomb.active_limit)):
            ax.plot(*limit(phi_deg, phi_w_deg, beta), "ko", ms=4)
    ax_p.set(yscale="log", ylim=(1, 1e3), title=r"(a) $P_{passive}$; dots: minimum")
    ax_a.set(ylim=(0, 0.8), title=r"(b) $P_{active}$; dots: maximum")
    for ax in (ax_p, ax_a):
        if cyc.reason is None:
            ax.axvline(cyc.alpha_deg, color="0.6", lw=0.8)
        ax.set(xlabel=r"$\alpha$ (deg)", ylabel=r"$P$ / ($\rho g h_0^2/2$)", xlim=(0, 90))
        ax.legend()
    fig.suptitle(rf"$\varphi$ = {phi_deg:g}°, $\varphi_w$ = {phi_w_deg:g}°")
    return fig


def write_figures(directory) -> list[Path]:
    """Write Figs. 5 and 6 (PNG) and Table 1 (CSV, Markdown) into `directory`; return the paths."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, fig in (("fig5_cyclic_slope.png", figure_5()), ("fig6_forces.png", figure_6())):
        with atomic_path(directory / name) as tmp:
            fig.savefig(tmp, dpi=130)
        paths.append(directory / name)
    return paths + write_table_1(directory)
