"""The reproduction report: Markdown and figures comparing a study's runs with the Coulomb theory
and answering the paper's open questions (docs/reproduction.md).

`write_report(measured, path, ...)` takes a `Measured`: the table of the measured runs, one
row per finished run with its role columns (setting, amplitude_m, initial_slope_deg, lid_kg,
base_material, sweep, at_ref, model, seed, wall_friction_deg) and the numbers of
`analysis.reports.measurements.measure_run`. Every section is written from what the runs hold and
left out when they hold nothing for it; the summary at the top collects each section's answer.

This module writes the sections in their order and holds the general ones (the forces at a flat
surface, the hardening, the flow, the cost). The open questions' sections live in one module each:
`analysis.reports.slope` (question 1), `analysis.reports.scaling` (2 and 3),
`analysis.reports.localisation` (4) and `analysis.reports.lid` (5). They share
`analysis.reports.context` (`Measured`, `Context`, the calibration and helpers on runs) and
`analysis.reports.document` (`Doc` and the numbers as text).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from analysis.reports.context import Context, Measured, _core_s, _starts
from analysis.reports.document import SUMMARY_MARK, Doc, _angle, _material_tag, _pm
from analysis.reports.lid import lid_section
from analysis.reports.localisation import localisation_section
from analysis.reports.measurements import passive_curve
from analysis.reports.scaling import scaling_section
from analysis.reports.slope import slope_section
from analysis.views import reproduction as rf
from analysis.views.figures import push_pull_figure, tracks_figure

# the figures of a report whose study has starts, a sweep, other settings and a lid (toward_the_edge.png
# too where 3 settings are calibrated)
FIGURES = ("starts.png", "slope_alternatives.png", "hardening.png", "speed_maps.png", "tracks.png", "push_pull.png",
           "scaling.png", "regions.png", "lid_slopes.png")


def write_report(m: Measured, path: Path) -> None:
    """Write the figures into <path's folder>/figures/<path's stem>/, the Markdown at `path` and
    its headline numbers (each with its interval and n) at `path` with suffix .json, each to a
    temporary name, then renamed."""
    if m.runs.empty:
        raise ValueError(f"study {m.study_name}: no finished run to report on ({len(m.missing)} missing)")
    path = Path(path)
    doc = Doc(m, path.parent / "figures" / path.stem, path.parent)
    ctx = Context.of(m)
    doc.h1(f"Reproduction of Evesque (2005) by simulation: study `{m.study_name}`")
    source = f" through their result files under `{m.results}/`" if m.results else ""
    doc.p(f"Written by `embankment reproduce` from the study file `{m.study_file}` ({len(m.runs)} "
          f"runs measured{source}, {len(m.missing)} missing). Every figure and number below comes from "
          f"these runs; the headline numbers are also in [{path.with_suffix('.json').name}]"
          f"({path.with_suffix('.json').name}). An ensemble is the runs of one setting differing only by seed, reported as "
          "mean +/- the half-width of its Student-t 95% interval, with n, unless said otherwise. Forces are in units of "
          "rho_bulk g h0^2/2 times the layer thickness (rho_bulk and h0 measured per run and "
          "cycle). Each run is split into a transient and a steady window (its last half); steady "
          "values are averages over that window.")
    doc.p("The model's own error (in-plane spheres and the default numerics against the most "
          "faithful setting) is measured in [speed-vs-error.md](speed-vs-error.md) in units of the "
          "run-to-run spread: it adds to the intervals below up to about the spread of one run.")
    doc.lines += ["## Summary", "", SUMMARY_MARK, ""]
    doc.runs_table()
    for section in (forces_section, slope_section, hardening_section, flow_section,
                    scaling_section, localisation_section, lid_section, cost_section):
        section(doc, ctx)
    doc.write(path)


# ---------------------------------------------------------------------------------------------
# sections

def forces_section(doc: "Doc", ctx: Context) -> None:
    doc.h2("1. Active and passive force at a horizontal surface, failure angles")
    if not ctx.materials:
        return
    rows = []
    for mat in sorted(ctx.materials.values(), key=lambda m: not m["is_base"]):
        t, g = mat["theory"], mat["runs"]
        rows.append([mat["setting"], _angle(mat), f"{mat['phi_w']:g}",
                     _pm(g["calib_P_passive_rel"]), _num(t, "P_passive", 2),
                     _pm(g["calib_P_active_rel"]), _num(t, "P_active", 2),
                     _pm(g["alpha_push_first_deg"]), _num(t, "alpha_passive_deg", 1),
                     _pm(g["alpha_pull_first_deg"]), _num(t, "alpha_active_deg", 1)])
    doc.table(["setting", "phi (deg), calibrated", "phi_w (deg)", "P_passive", "Coulomb",
               "P_active", "Coulomb", "alpha push (deg)", "Coulomb", "alpha pull (deg)", "Coulomb"], rows)
    doc.p("The first push of a flat pile drives it to passive failure and the first pull to active "
          "failure; the forces are the medians over the last 30% of each half cycle "
          "(`analysis.physics.calibration`). phi is calibrated from their ratio with phi_w set to the "
          "contact wall friction (" + "; ".join(f"{m['setting']}: from {m['source']}, n = {len(m['phi_values'])}"
                                                for m in ctx.materials.values()) + "), so "
          "where it comes from these runs the *ratio* agrees with Coulomb by construction; the absolute "
          "forces and the failure angles are the test. The failure angle is the plane through the "
          "foot of the wall that best separates the grains that moved more than a quarter of the "
          "stroke (`analysis.physics.surface.failure_angles`).")
    doc.caption(ctx.ref[(ctx.ref["initial_slope_deg"] == 0) & (ctx.ref["lid_kg"] == 0)])
    for mat in ctx.materials.values():
        g, tag = mat["runs"], _material_tag(mat)
        doc.number(f"{tag}.phi_calibrated_deg", mat["phi_values"], "deg", setting=mat["setting"])
        for col, name in (("calib_P_passive_rel", "P_passive_rel"), ("calib_P_active_rel", "P_active_rel"),
                          ("alpha_push_first_deg", "alpha_push_first_deg"),
                          ("alpha_pull_first_deg", "alpha_pull_first_deg")):
            doc.number(f"{tag}.{name}", g[col], "rho g h0^2/2 L" if "rel" in name else "deg", setting=mat["setting"])
    base, t = ctx.base, ctx.theory
    if base and t:
        g = base["runs"]
        doc.finding(f"Forces at a flat surface ({base['setting']}): P_passive "
                    f"{_pm(g['calib_P_passive_rel'])} against Coulomb's {t['P_passive']:.2f}, P_active "
                    f"{_pm(g['calib_P_active_rel'])} against {t['P_active']:.2f}, for the calibrated "
                    f"phi = {_angle(base)} deg (phi_w = {base['phi_w']:g} deg); "
                    f"first-push failure angle {_pm(g['alpha_push_first_deg'])} deg against "
                    f"{t['alpha_passive_deg']:.1f}, first pull {_pm(g['alpha_pull_first_deg'])} against "
                    f"{t['alpha_active_deg']:.1f}.")


def hardening_section(doc: "Doc", ctx: Context) -> None:
    doc.h2("3. Hardening of the passive force as the slope forms")
    starts, t = _starts(ctx), ctx.theory
    pts = [pd.DataFrame({"beta_deg": ctx.per_cycle[r.run_id]["beta_deg"],
                         "P_max_rel": ctx.per_cycle[r.run_id]["P_max_rel"],
                         "label": "flat start" if r.initial_slope_deg == 0 else f"start {r.initial_slope_deg:g} deg"})
           for r in starts.itertuples() if "P_max_rel" in ctx.per_cycle[r.run_id]]
    if not pts or not t or ctx.ref_flat.empty:
        return
    base = ctx.base
    points = pd.concat(pts).dropna()
    hi = max(points["beta_deg"].max(), t["beta_cyclic_deg"] or 0) + 2
    betas = np.linspace(min(points["beta_deg"].min(), 0), hi, 120)
    doc.figure(rf.hardening_figure(points, betas, passive_curve(base["phi"], base["phi_w"], betas),
                                   {**t, "phi_deg": base["phi"], "phi_w_deg": base["phi_w"]}),
               "hardening.png", "Peak push force of every cycle against that cycle's slope; the line "
               "is Coulomb's passive force P_passive(beta) for the calibrated angles", starts)
    g = ctx.ref_flat
    cyclic = t["P_passive_cyclic"]
    doc.table(["flat start, largest stroke", "P_max measured", "Coulomb P_passive"],
              [["first cycle (flat)", _pm(g["P_max_rel_first"]), f"{t['P_passive']:.2f}"],
               ["steady window", _pm(g["P_max_rel_steady"]),
                f"{cyclic:.2f} (at beta_cyclic)" if cyclic else "no cyclic solution"]])
    ratio = (g["P_max_rel_steady"] / g["P_max_rel_first"]).dropna()
    doc.number("base.hardening_ratio", ratio, "", coulomb=cyclic / t["P_passive"] if cyclic else None)
    doc.p("Table 1 of the paper predicts that the passive force grows as the slope reaches "
          "beta_cyclic while the bulk does not change: the hardening is a change of shape.")
    if cyclic:
        doc.finding(f"Hardening: the peak push force grows by {_pm(ratio)} from the first cycle to "
                    f"the steady window; Coulomb gives {cyclic / t['P_passive']:.2f} from beta = 0 "
                    "to beta_cyclic.")


def flow_section(doc: "Doc", ctx: Context) -> None:
    doc.h2("4. The flow: speed maps (Fig. 15), tracks (Fig. 13), push and pull (Fig. 16)")
    sweep = ctx.sweep
    amps = sorted(sweep["amplitude_m"].unique())
    if amps:
        first = [sweep[sweep["amplitude_m"] == a].sort_values("seed").iloc[0] for a in dict.fromkeys((amps[0], amps[-1]))]
        panels = [(f"x0 = {r.amplitude_m * 1e3:g} mm (run {r.run_id}), steady window of "
                   f"{r.n_cycles - r.steady_from_cycle} cycles", ctx.analyses[r.run_id]["steady"]) for r in first]
        doc.figure(rf.speed_map_figure(panels), "speed_maps.png",
                   "Mean displacement per cycle over the steady window, smallest and largest stroke "
                   "(one seed each; the ensembles' numbers are in the table below)", pd.DataFrame(first))
    lids = ctx.ref[ctx.ref["lid_kg"] > 0]
    candidates = lids if len(lids) else ctx.ref_flat
    if len(candidates):
        r = candidates.sort_values("seed").iloc[0]
        doc.figure(tracks_figure(ctx.analyses[r.run_id]["full"]), "tracks.png",
                   f"Tracks of grains chosen at fixed points of the pile, {r.setting} (run {r.run_id}, "
                   f"all {r.n_cycles} cycles)", pd.DataFrame([r]))
    if len(ctx.ref_flat):
        r = ctx.ref_flat.sort_values("seed").iloc[0]
        fig = push_pull_figure(ctx.analyses[r.run_id]["steady"])
        if fig is not None:
            doc.figure(fig, "push_pull.png", f"Mean displacement over the push and over the pull, "
                       f"{r.setting} (run {r.run_id}, steady window)", pd.DataFrame([r]))
    rows = [[s, len(g), _pm(g["speed"] * 1e3), _pm(g["drift_u"] * 1e3), _pm(g["divergence_ratio"]),
             _pm(g["roll_flux"] * 1e6), _pm(g["counter_flux"] * 1e6), _pm(g["w_wall"] * 1e3),
             _pm(g["u_surface"] * 1e3), _negative(g["w_wall"]), _negative(g["u_surface"])]
            for s, g in ctx.runs.groupby("setting", sort=False)]
    doc.table(["setting", "runs", "speed (mm/cycle)", "drift u (mm/cycle)", "divergence ratio",
               "roll flux (mm^2/cycle)", "counter-roll flux", "w at the wall (mm/cycle)",
               "u at the surface (mm/cycle)", "w_wall < 0", "u_surface < 0"], rows)
    doc.p("The paper's roll goes down along the wall (w < 0 in the wall layer, 3 D thick), up and "
          "away from the wall along the shear band, and back toward the wall down the free surface "
          "(u < 0 in the surface layer, 3 D thick); its stream function is positive (`roll flux`, "
          "the largest psi, the grain area carried round per cycle); a roll turning the other way "
          "shows as `counter-roll flux` (minus the smallest psi). Speeds are the noise-corrected "
          "|mean displacement per cycle| averaged over the cells of the steady window "
          "(`analysis.reports.measurements.cell_speed`). A steady flow between the fixed walls has no net "
          "horizontal flux, so `drift u` (the mean u over the cells) measures what is not steady "
          "(the pile compacting or creeping toward the far wall); the divergence ratio is 0 for an "
          "incompressible flow and about 0.7 for noise (`analysis.physics.convection.divergence_ratio`).")
    for s, g in ctx.runs.groupby("setting", sort=False):
        doc.number(f"roll_flux_m2_per_cycle[{s}]", g["roll_flux"], "m^2/cycle")
        doc.number(f"counter_flux_m2_per_cycle[{s}]", g["counter_flux"], "m^2/cycle")
    g = ctx.runs
    doc.finding(f"Roll direction over all {len(g)} runs: down along the wall in {_negative(g['w_wall'])}, "
                f"toward the wall along the surface in {_negative(g['u_surface'])}; the paper's roll "
                f"(psi > 0) carries {_pm(g['roll_flux'] * 1e6)} mm^2/cycle against "
                f"{_pm(g['counter_flux'] * 1e6)} for a counter roll.")


def cost_section(doc: "Doc", ctx: Context) -> None:
    doc.h2("Cost")
    runs = ctx.runs
    core = _core_s(runs)
    rate = pd.to_numeric(runs["particle_steps_per_s"], errors="coerce").median()
    doc.number("cost.core_hours", value=float(core.sum() / 3600), unit="core-h", n=len(runs))
    doc.p(f"Measured: {len(runs)} runs took {core.sum() / 3600:.2f} core-hours of LIGGGHTS, every "
          f"attempt of a run counted (the legs an until-steady run was extended by, and an "
          f"interrupted attempt's work redone from its checkpoint); median {core.median():.0f} "
          f"core-s per run, {rate:.3g} particle-steps/s per core, while the machine ran other work too.")
    for label, (n, steps) in doc.m.projections.items():
        doc.p(f"{label}: {n} runs, about {steps:.3g} particle-steps (grain count estimated from the "
              f"scene), i.e. about {steps / rate / 3600:.3g} core-hours at that rate.")


# numbers as text

def _num(d, key, digits) -> str:
    return "" if d is None or d.get(key) is None else f"{d[key]:.{digits}f}"


def _negative(values) -> str:
    v = pd.Series(values, dtype=float).dropna()
    return f"{int((v < 0).sum())} of {len(v)}"
