"""The reproduction report: Markdown and figures comparing a study's runs with the Coulomb theory
and answering the paper's open questions (docs/reproduction.md).

`write_report(measured, path, ...)` takes a `Measured`: the table of the measured runs, one
row per finished run with its role columns (setting, amplitude_m, initial_slope_deg, lid_kg,
base_material, sweep, at_ref, model, seed, wall_friction_deg) and the numbers of
`analysis.reports.measurements.measure_run`. Every section is written from what the runs hold and
left out when they hold nothing for it; the summary at the top collects each section's answer.
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats
from scipy.constants import g as GRAVITY_M_S2

from analysis.io.atomic import atomic_path, write_text_atomic
from analysis.io.store import jsonable
from analysis.views import reproduction as rf
from analysis.views.figures import push_pull_figure, tracks_figure
from analysis.reports.answers import (HEADER as ANSWER_HEADER, Answer, close_against_theory, close_difference,
                                      close_exponent)
from analysis.reports.measurements import local_exponents, passive_curve, power_law
from analysis.errors import InvalidParameter
from analysis.physics.calibration import cyclic_uncertainty
from analysis.physics.coulomb import predict
from analysis.physics.design import runs_for_difference
from analysis.physics.statistics import compare_to_theory, t_interval

FIGURES = ("starts.png", "hardening.png", "speed_maps.png", "tracks.png", "push_pull.png",
           "scaling.png", "regions.png", "lid_slopes.png")
SUMMARY_MARK = "<!-- summary -->"
DRIFT_SHARE = 0.3  # |mean u| / speed above which a stroke's mean flow is a creep, not a steady roll


@dataclass
class Measured:
    """What the report is written from: `runs` (above), `per_cycle` run id -> per-cycle table,
    `analyses` run id -> {"full", "steady"} Analyses, the study's name and file, where its run
    folders are, the ids not finished, and the particle-steps of other studies to project."""

    runs: pd.DataFrame
    per_cycle: dict
    analyses: dict
    study_name: str
    study_file: str
    run_folders: str
    missing: list
    projections: dict = field(default_factory=dict)   # label -> (runs, particle-steps)
    results: str = ""   # the folder of the result files the runs were read from
    # phi (deg) of each seed of a calibration apart from the runs, by material (the runs' `material`
    # value; None: the base's), and the folder they were read from
    calibration_phi_deg: dict = field(default_factory=dict)
    calibration_source: str = ""
    # the base pile shaken in its box (the vibrated angle of repose), one row a run: seed,
    # beta_initial_deg, beta_steady_deg, speed (m per cycle); and their folder
    repose: pd.DataFrame | None = None
    repose_source: str = ""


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


@dataclass
class Context:
    """The ensembles the sections share."""

    runs: pd.DataFrame
    ref: pd.DataFrame        # at the sweep's largest stroke
    sweep: pd.DataFrame      # flat start, free surface, base material
    ref_flat: pd.DataFrame   # both
    materials: dict          # material (the runs' `material` value) -> calibration and theory
    per_cycle: dict
    analyses: dict
    repose: pd.DataFrame | None = None   # `Measured.repose`
    repose_source: str = ""

    @classmethod
    def of(cls, m: Measured) -> "Context":
        runs = m.runs
        ref, sweep = runs[runs["at_ref"]], runs[runs["sweep"]]
        return cls(runs, ref, sweep, ref[ref["sweep"]], calibrate(ref, m.calibration_phi_deg, m.calibration_source),
                   m.per_cycle, m.analyses, m.repose, m.repose_source)

    @property
    def base(self):
        return next((m for m in self.materials.values() if m["is_base"]), None)

    @property
    def theory(self):
        return self.base["theory"] if self.base else None


def _beta_cyclic_sd(phi, phi_w, phi_se, theory) -> float:
    """The standard uncertainty of beta_cyclic that the calibrated phi's standard error carries
    (phi_w is the contact wall friction, taken as exact: its own effect is stated apart)."""
    if theory is None or theory["cyclic_reason"] is not None or not np.isfinite(phi_se):
        return float("nan")
    try:
        return cyclic_uncertainty(phi, phi_w, [[phi_se ** 2, 0.0], [0.0, 0.0]])["beta_cyclic_deg_sd"]
    except ValueError:  # the interval reaches where no cyclic solution exists
        return float("nan")


def calibrate(ref: pd.DataFrame, calibration_phi_deg: dict | None = None, calibration_source: str = "") -> dict:
    """Per material: phi from the first cycle of its flat, free runs at the reference stroke
    (mean, SE and the seeds' values), phi_w the contact wall friction, Coulomb's prediction and
    the uncertainty of beta_cyclic propagated from phi's. Where a material has seeds of a
    calibration of its own (`calibration_phi_deg[material]`, the base's also under None; read from
    `calibration_source`), they replace the runs' first cycles: more seeds of the same measurement,
    made apart from the runs."""
    out, calibration = {}, calibration_phi_deg or {}
    flat = ref[(ref["initial_slope_deg"] == 0) & (ref["lid_kg"] == 0)]
    for material, g in flat.groupby("material", sort=False):
        is_base = bool(g["base_material"].iloc[0])
        seeds = calibration.get(material, ()) + (calibration.get(None, ()) if is_base else ())
        own = len(seeds) > 0
        phi = pd.Series(seeds, dtype=float) if own else g["calib_phi_from_ratio_deg"].dropna()
        phi_w = float(g["wall_friction_deg"].iloc[0])
        mean_phi = float(phi.mean()) if len(phi) else float("nan")
        theory = predict(mean_phi, phi_w) if 0 < mean_phi < 89 else None
        out[material] = {
            "is_base": is_base, "setting": g["setting"].iloc[0], "phi": mean_phi, "phi_err": _sem(phi), "phi_w": phi_w,
            "phi_values": phi.to_numpy(), "runs": g, "theory": theory,
            "beta_cyclic_sd": _beta_cyclic_sd(mean_phi, phi_w, _sem(phi), theory),
            "source": calibration_source if own else "the first cycle of these runs"}
    return out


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


def slope_section(doc: "Doc", ctx: Context) -> None:
    doc.h2("2. The slope reached under cycles, from a flatter and a steeper start")
    starts = _starts(ctx)
    if starts.empty:
        return
    beta_c = ctx.theory["beta_cyclic_deg"] if ctx.theory else None
    series, steady_from, rows = {}, {}, []
    for slope, g in starts.groupby("initial_slope_deg"):
        label = "flat start" if slope == 0 else f"start at {slope:g} deg"
        series[label] = _slopes(ctx, g)
        steady_from[label] = int(g["steady_from_cycle"].min())
        rows.append([label, len(g), _pm(g["beta_initial_deg"]), _pm(g["beta_steady_deg"]),
                     _pm(g["alpha_push_deg"]), _pm(g["alpha_pull_deg"])])
    doc.figure(rf.slope_starts_figure(series, beta_c, steady_from), "starts.png",
               "Free-surface slope near the wall per cycle (phase 0), mean +/- SD of each start", starts)
    doc.table(["start", "runs", "beta after settling (deg)", "steady beta (deg)",
               "steady alpha push (deg)", "steady alpha pull (deg)"], rows)
    if beta_c is None:
        return
    t = ctx.theory
    doc.p(f"Coulomb's cyclic slope for the calibrated phi = {ctx.base['phi']:.1f} deg, phi_w = "
          f"{ctx.base['phi_w']:g} deg is beta_cyclic = {beta_c:.1f} deg, where the push and pull "
          f"fail on the same plane, alpha_cyclic = {t['alpha_cyclic_deg']:.1f} deg.")
    parts, tests = [], []
    sd = ctx.base["beta_cyclic_sd"]
    phi, phi_se = ctx.base["phi"], ctx.base["phi_err"]
    for slope, g in starts.groupby("initial_slope_deg"):
        v = g["beta_steady_deg"].dropna()
        parts.append(f"{'flat' if slope == 0 else f'{slope:g} deg'} start: {_pm(v)} deg "
                     f"({_against(v, beta_c, sd)})")
        for name, target, target_sd in ((f"beta_cyclic ({beta_c:.1f} deg)", beta_c, sd),
                                        (f"phi ({phi:.1f} deg)", phi, phi_se)):
            tests.append(_theory_test(name, slope, v, target, target_sd))
    doc.number("base.beta_cyclic_deg", value=beta_c, sd=sd, unit="deg", note="Coulomb, at the calibrated phi")
    for slope, g in starts.groupby("initial_slope_deg"):
        v = g["beta_steady_deg"].dropna()
        extra = {}
        if len(v) > 1 and np.isfinite(sd):
            c = compare_to_theory(v, beta_c, sd)
            extra = {"minus_beta_cyclic_deg": c.difference, "p_value": c.p_value}
        doc.number(f"base.beta_steady_deg.start_{slope:g}", v, "deg", **extra)
    unc = f" +/- {sd:.1f} (standard uncertainty from phi's)" if np.isfinite(sd) else ""
    doc.p(f"beta_cyclic carries the uncertainty of the calibrated phi{unc}; phi_w is taken as the "
          "contact wall friction, and moving it by 5 deg moves beta_cyclic by "
          f"{_phi_w_sensitivity(ctx.base):.1f} deg (docs/calibration.md: the joint fit does not pin "
          "phi_w down), so a slope that differs from beta_cyclic here may still agree with it at "
          "another phi_w.")
    repose = []
    for slope, g in starts.groupby("initial_slope_deg"):
        v = g["beta_steady_deg"].dropna()
        repose.append(f"{'flat' if slope == 0 else f'{slope:g} deg'} start {_against(v, phi, phi_se)}")
        if len(v) > 1 and np.isfinite(phi_se):
            c = compare_to_theory(v, phi, phi_se)
            doc.number(f"base.beta_steady_minus_phi_deg.start_{slope:g}", value=c.difference, sd=c.combined_sd,
                       unit="deg", p_value=c.p_value, n=c.n)
    doc.p(f"The other alternative, the angle of repose: in Coulomb's reading the steepest stable slope "
          f"is phi itself (the paper's condition beta < phi), here {phi:.1f} deg (standard error "
          f"{phi_se:.1f}): " + "; ".join(repose) + ".")
    vibrated = _vibrated_repose(doc, ctx, starts, tests)
    _slope_answer(doc, ctx, starts, tests)
    doc.finding(f"Slope under cycles against beta_cyclic = {beta_c:.1f}{unc} deg: " + "; ".join(parts)
                + f". Against the repose angle phi = {phi:.1f} deg: " + "; ".join(repose) + "." + vibrated)


def _shaken_motion(shaken: pd.DataFrame, starts: pd.DataFrame) -> str:
    """How much the shaken pile's grains move against the bulldozed pile's, in words."""
    speed = shaken["speed"].dropna()
    if speed.empty or "speed" not in starts:
        return ""
    return (f", its grains moving {_pm(speed * 1e3)} mm/cycle over the steady window, against "
            f"{_pm(starts['speed'].dropna() * 1e3)} under the wall (every start)")


def gamma(amplitude_m, period_s):
    """The peak acceleration of x(t) = x0 (1 - cos(2 pi t / T)) / 2, in units of g."""
    return 0.5 * np.asarray(amplitude_m, float) * (2 * np.pi / np.asarray(period_s, float)) ** 2 / GRAVITY_M_S2


def _at_the_walls_motion(shaken: pd.DataFrame, starts: pd.DataFrame) -> pd.DataFrame:
    """The shaken runs whose box moves as the starts' wall does (same stroke and period)."""
    x0, period = float(starts["amplitude_m"].iloc[0]), float(starts["period_s"].iloc[0])
    return shaken[np.isclose(shaken["amplitude_m"], x0) & np.isclose(shaken["period_s"], period)]


def _shaken_by_acceleration(doc: "Doc", ctx: Context, starts: pd.DataFrame) -> None:
    """The shaken pile's slope against the box's peak acceleration Gamma g, beside Coulomb's sliding
    block: a slope beta under a horizontal Gamma g toward its foot slides once beta + atan(Gamma)
    exceeds the pile's friction angle phi_s, so a pile shaken harder than it can hold relaxes to
    phi_s - atan(Gamma). phi_s of each settled pile (seed) is its steady slope at the wall's own
    motion plus atan of that motion's Gamma; the prediction for a run is the smaller of phi_s -
    atan(Gamma) (at least 0: beyond atan(Gamma) = phi_s both half cycles fail and the surface flows
    flat) and the slope it settled at (a pile already below it does not move). Only where the shaken
    runs hold more than one acceleration."""
    shaken = ctx.repose.assign(gamma=gamma(ctx.repose["amplitude_m"], ctx.repose["period_s"]))
    if shaken["gamma"].round(4).nunique() < 2:
        return
    own = _at_the_walls_motion(shaken, starts)
    phi_s = (own["beta_steady_deg"] + np.degrees(np.arctan(own["gamma"]))).groupby(own["seed"]).mean()
    rows = []
    for (x0, period), g in shaken.groupby(["amplitude_m", "period_s"], sort=False):
        gam = float(g["gamma"].iloc[0])
        known = g[g["seed"].isin(phi_s.index)]
        line = np.maximum(known["seed"].map(phi_s) - np.degrees(np.arctan(gam)), 0.0)
        predicted = np.minimum(known["beta_initial_deg"], line)
        diff = known["beta_steady_deg"] - predicted
        rows.append((gam, [f"{x0 * 1e3:g}", f"{period:g}", f"{gam:.3f}", len(g), _pm(g["beta_initial_deg"]),
                           _pm(g["beta_steady_deg"]), _pm(g["speed"] * 1e3), _pm(predicted), _pm(diff)]))
        doc.number(f"shaken.beta_steady_deg[Gamma={gam:.3f}]", g["beta_steady_deg"], "deg",
                   amplitude_m=float(x0), period_s=float(period), predicted_deg=predicted.tolist())
    doc.table(["x0 (mm)", "T (s)", "Gamma (peak acceleration / g)", "runs", "slope after settling (deg)",
               "steady slope (deg)", "grain speed (mm/cycle)", "Coulomb: phi_s - atan(Gamma) (deg)",
               "measured - Coulomb (deg)"], [r for _, r in sorted(rows, key=lambda t: t[0])])
    bulldozed = starts["beta_steady_deg"].dropna()
    reach = ""
    if len(phi_s) and len(bulldozed):
        need = float(np.tan(np.radians(phi_s.mean() - bulldozed.mean())))
        own_gamma = float(gamma(starts["amplitude_m"].iloc[0], starts["period_s"].iloc[0]))
        reach = (f" Coulomb's line meets the bulldozed steady slope ({bulldozed.mean():.1f} deg, every start) at "
                 f"Gamma = tan(phi_s - beta) = {need:.2f}, {need / own_gamma:.1f} times the wall's own {own_gamma:.3f}.")
    doc.p("The same seeds' piles shaken harder (at another period the timestep, a whole fraction of the half cycle, "
          "differs a little, and so does each settled pile: "
          "compare the slopes after settling): every run of the shaken study by the peak acceleration of its "
          "box. Coulomb's sliding block says a slope beta under a horizontal Gamma g toward its foot slides once "
          "beta + atan(Gamma) exceeds the pile's friction angle phi_s, so a pile shaken beyond what it holds "
          "relaxes to phi_s - atan(Gamma); phi_s of each pile (seed) is its steady slope at the wall's own "
          f"motion plus atan of that motion's Gamma ({', '.join(f'{v:.1f}' for v in phi_s)} deg), a pile "
          "already below the line stays where it settled, and beyond atan(Gamma) = phi_s both half cycles "
          "fail and the surface flows flat (0 deg). The last column is each run's slope less its own "
          "pile's prediction (mean +/- t95, n)." + reach)


def _same_piles(g: pd.DataFrame, shaken: pd.DataFrame) -> pd.DataFrame | None:
    """The start's runs and the shaken runs side by side by seed (columns `wall`, `shaken`: steady
    slopes), where every shaken run has a run of this start with its seed that settled to its
    slope (to 0.01 deg: the same settled pile); None otherwise."""
    pairs = g[["seed", "beta_initial_deg", "beta_steady_deg"]].merge(shaken, on="seed", suffixes=("", "_shaken"))
    if len(pairs) != len(shaken) or len(pairs) < 2 or \
            not np.allclose(pairs["beta_initial_deg"], pairs["beta_initial_deg_shaken"], atol=0.01):
        return None
    return pd.DataFrame({"wall": pairs["beta_steady_deg"], "shaken": pairs["beta_steady_deg_shaken"]})


def _theory_test(name: str, slope: float, values, target: float, target_sd: float) -> dict:
    """A start's steady slopes against one alternative of question 1 that is a theory value: the
    difference and the p of `compare_to_theory` (NaN where it cannot be made)."""
    v = pd.Series(values, dtype=float).dropna()
    diff, p = float(v.mean() - target) if len(v) else float("nan"), float("nan")
    if len(v) >= 2 and np.isfinite(target_sd):
        c = compare_to_theory(v, target, target_sd)
        diff, p = c.difference, c.p_value
    return {"alternative": name, "start": slope, "values": v, "difference": diff, "p": p,
            "theory_sd": target_sd}


def _vibrated_repose(doc: "Doc", ctx: Context, starts: pd.DataFrame, tests: list) -> str:
    """Each start's steady slope against the vibrated angle of repose (the steady slopes of the
    same pile shaken in its box by the wall's x(t), `Context.repose`): Welch's t, as both sides are
    ensembles of seeds, and a paired t where the shaken runs start from the very piles of a start
    (same seeds, same settled slope); each start's test is appended to `tests` (the paired p where
    there is one). Returns the finding's sentence ("" without such runs)."""
    if ctx.repose is None or ctx.repose.empty:
        doc.p("The angle of repose of the pile under vibration is not measured for this study (no `repose` "
              "results named in its study file).")
        return ""
    own = _at_the_walls_motion(ctx.repose, starts)
    if own.empty:
        doc.p(f"The pile shaken in its box (`{ctx.repose_source}`) has no run at the wall's own x(t) (x0 = "
              f"{starts['amplitude_m'].iloc[0] * 1e3:g} mm, T = {starts['period_s'].iloc[0]:g} s) to compare with.")
        _shaken_by_acceleration(doc, ctx, starts)
        return ""
    v = own["beta_steady_deg"]
    doc.number("base.vibrated_repose_deg", v, "deg", note=f"the pile shaken in its box; {ctx.repose_source}")
    parts = []
    for slope, g in starts.groupby("initial_slope_deg"):
        b = g["beta_steady_deg"].dropna()
        label = "flat" if slope == 0 else f"{slope:g} deg"
        name = f"the vibrated repose angle at the wall's x(t) ({v.mean():.1f} deg)"
        if len(b) < 2 or len(v) < 2:
            parts.append(f"{label} start {b.mean() - v.mean():+.1f} deg (n = {len(b)} and {len(v)}: not settled)")
            tests.append({"alternative": name, "start": slope, "values": b, "difference": float(b.mean() - v.mean()),
                          "p": float("nan"), "shaken": v})
            continue
        test = stats.ttest_ind(b, v, equal_var=False)
        verdict = "differs" if test.pvalue < 0.05 else "not distinguishable"
        text = (f"{label} start {b.mean() - v.mean():+.1f} deg (Welch t = {test.statistic:.2f}, "
                f"p = {test.pvalue:.2g}, {len(b)} and {len(v)} runs: {verdict}")
        extra = {}
        pairs = _same_piles(g, own[["seed", "beta_initial_deg", "beta_steady_deg"]])
        if pairs is not None:
            paired = stats.ttest_rel(pairs["wall"], pairs["shaken"])
            d = pairs["wall"] - pairs["shaken"]
            text += (f"; the same {len(d)} settled piles, paired: {_pm(d)} deg, t = {paired.statistic:.2f}, "
                     f"p = {paired.pvalue:.2g}: {'differs' if paired.pvalue < 0.05 else 'not distinguishable'}")
            extra = {"paired_difference_deg": d.tolist(), "paired_t": float(paired.statistic),
                     "paired_p_value": float(paired.pvalue)}
        tests.append({"alternative": name, "start": slope, "values": b, "difference": float(b.mean() - v.mean()),
                      "p": float(paired.pvalue) if pairs is not None else float(test.pvalue), "shaken": v,
                      "paired": pairs is not None})
        parts.append(text + ")")
        doc.number(f"base.beta_steady_minus_vibrated_repose_deg.start_{slope:g}", value=float(b.mean() - v.mean()),
                   unit="deg", welch_t=float(test.statistic), p_value=float(test.pvalue), n=len(b), **extra)
    doc.p(f"The third alternative, the angle of repose under vibration: the same pile, started steep, its "
          f"whole box shaken by the wall's own x(t) with the wall at rest in it (`bulldozer.drive = "
          f"\"box\"`; results in `{ctx.repose_source}`), has a steady slope of {_pm(v)} deg"
          + _shaken_motion(own, starts) + ". Against it: " + "; ".join(parts) + ".")
    _shaken_by_acceleration(doc, ctx, starts)
    return f" Against the vibrated repose angle {_pm(v)} deg: " + "; ".join(parts) + "."


def _slope_answer(doc: "Doc", ctx: Context, starts: pd.DataFrame, tests: list) -> None:
    """Question 1's row of the answers: for each alternative, the starts whose steady slope differs
    from it (p < 0.05); settled when one alternative holds for every start and every other one
    fails for every start, or every alternative fails. Open alternatives get the runs per start
    that would resolve the smallest difference still open."""
    table = pd.DataFrame(tests)
    if table.empty:
        return
    core = float(_core_s(starts).median())
    verdicts, holds, fails, closes = [], [], [], []
    for name, g in table.groupby("alternative", sort=False):
        differ = g[g["p"] < 0.05]
        open_ = g[~(g["p"] < 0.05)]
        verdicts.append(f"{name}: {len(differ)} of {len(g)} starts differ")
        if differ.empty and g["p"].notna().all():
            holds.append(name)
        elif open_.empty:
            fails.append(name)
        if open_.empty:
            continue
        delta = float(open_["difference"].abs().min())
        groups = list(open_["values"])
        if "shaken" in g and g["shaken"].notna().any():
            how = close_difference(groups + [open_["shaken"].iloc[0]], delta, core, ensembles=len(open_) + 1)
        else:
            how = close_against_theory(groups, delta, float(g["theory_sd"].iloc[0]), core)
        closes.append(f"{name}: {how}")
    mean = "; ".join(f"{'flat' if s == 0 else f'{s:g} deg'} start {_pm(g['beta_steady_deg'])} deg"
                     for s, g in starts.groupby("initial_slope_deg"))
    n_alt = table["alternative"].nunique()
    settled = (len(holds) == 1 and len(fails) == n_alt - 1) or len(fails) == n_alt
    answer = (f"steady slopes {mean}; " + (f"consistent with {holds[0]}, with no other tested" if settled and holds else
                                           "none of them" if settled else
                                           "no alternative is singled out") + f" ({'; '.join(verdicts)})")
    if not any("shaken" in t for t in tests):
        settled = False
        closes.append("the vibrated repose angle: not measured (a study of this pile shaken in its box, "
                      "`bulldozer.drive = \"box\"`, named by the study file's `repose`)")
    others = ctx.ref[~ctx.ref["base_material"] & (ctx.ref["initial_slope_deg"] > 0)]
    if others.empty:
        words, close = _second_regime(ctx)
        answer += words
        closes.append(close)
    doc.answer(Answer("1. Slope selection: beta_cyclic, the repose angle or the vibrated one?", answer,
                      "each start's ensemble against beta_cyclic and phi with their uncertainty (t, n - 1 dof), "
                      "against the shaken pile by Welch's t (paired where they are the same piles); "
                      f"n = {'/'.join(str(len(g)) for _, g in starts.groupby('initial_slope_deg'))} per start",
                      settled, "; ".join(closes)))


def _second_regime(ctx: Context) -> tuple[str, str]:
    """Question 1 in the other friction regimes, where only flat starts were run: (their steady
    slopes against their own beta_cyclic, for the answer; why no sloped start was run and what
    it would take, for what would close it). An equal-mass start pivoted at L/2 meets the wall at
    h0 - (L/2) tan(beta), so in a box of length L no such start is steeper than atan(2 h0 / L)."""
    words, closes = [], []
    for mat in ctx.materials.values():
        t = mat["theory"]
        if mat["is_base"] or t is None or t["cyclic_reason"]:
            continue
        g = mat["runs"]
        g = g[(g["drive"] == "wall") & (g["lid_kg"] == 0)]
        v, beta_c, sd = g["beta_steady_deg"].dropna(), t["beta_cyclic_deg"], mat["beta_cyclic_sd"]
        if v.empty:
            continue
        test = (f", p = {compare_to_theory(v, beta_c, sd).p_value:.2g}" if len(v) > 1 and np.isfinite(sd) else
                ", untested: phi's interval reaches where no cyclic solution exists" if len(v) > 1 else "")
        drift = slope_drift(ctx.per_cycle, g).dropna()
        words.append(f"{mat['setting']} (phi {mat['phi']:.1f} deg): flat start {_pm(v)} deg against its beta_cyclic "
                     f"{beta_c:.1f}" + (f" +/- {sd:.1f}" if np.isfinite(sd) else "") + test
                     + (f" (drifting {_pm(drift)} deg/cycle over its window)" if len(drift) else ""))
        h0, length = float(g["h0_nominal_m"].iloc[0]), float(g["length_m"].iloc[0])
        steepest = math.degrees(math.atan(2 * h0 / length))
        closes.append(f"{mat['setting']}: its box ({length:g} m, for its cyclic wedge) holds no equal-mass start "
                      f"steeper than {steepest:.1f} deg (the surface would meet the floor at the wall), against its "
                      f"beta_cyclic {beta_c:.1f}; the box grows with h0, so starts at and above it need an equal-mass "
                      "surface pivoted nearer the wall than L/2 (`geometry.initial_slope_pivot` offers L/2 and the "
                      "wall, which adds grains)")
    if not words:
        return "", ("a second friction regime: no sloped start measured outside the base material (the regime's "
                    "starts at its own beta_cyclic and steeper, with as many runs per start)")
    return ("; the second friction regime, flat starts only: " + "; ".join(words),
            "a second friction regime's sloped starts: none measured; " + "; ".join(closes))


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


def scaling_section(doc: "Doc", ctx: Context) -> None:
    doc.h2("5. Open questions")
    doc.h3("How do convection and diffusion scale with the stroke?")
    sweep = ctx.sweep
    if sweep["amplitude_m"].nunique() < 2:
        return
    sw = sweep.groupby("amplitude_m")[["speed", "roll_flux", "D_xx", "drift_u", "beta_steady_deg",
                                       "calib_phi_from_ratio_deg"]].agg(["mean", "sem", _ci, "count"])
    sw.columns = [a if b == "mean" else f"{a}_{b.strip('_')}" for a, b in sw.columns]
    sw = sw.rename(columns={"speed_count": "n"}).reset_index()
    sw["drift_share"] = sw["drift_u"].abs() / sw["speed"]
    creeping = sw.loc[sw["drift_share"] > DRIFT_SHARE, "amplitude_m"].tolist()
    fits = {q: power_law(sweep["amplitude_m"], sweep[q]) for q in ("speed", "roll_flux")}
    d_fit = power_law(sweep["speed"], sweep["D_xx"])
    doc.figure(rf.scaling_figure(sw, fits, sweep, d_fit), "scaling.png",
               "Convection speed and roll flux against stroke (ensemble mean +/- Student-t 95%), and the "
               "diffusion coefficient against the convection speed, one point per run (steady windows)", sweep)
    h0 = float(sweep["h0_nominal_m"].iloc[0])
    doc.table(["x0 (mm)", "x0/h0", "runs", "speed (mm/cycle)", "speed / x0", "|drift u| / speed",
               "roll flux (mm^2/cycle)", "D_xx (mm^2/cycle)", "steady beta (deg)", "phi from cycle 0 (deg)"],
              [[f"{r.amplitude_m * 1e3:g}", f"{r.amplitude_m / h0:.3f}", int(r.n),
                f"{r.speed * 1e3:.3g} +/- {r.speed_ci * 1e3:.2g}", f"{r.speed / r.amplitude_m:.3g}",
                f"{r.drift_share:.2f}", f"{r.roll_flux * 1e6:.3g} +/- {r.roll_flux_ci * 1e6:.2g}",
                f"{r.D_xx * 1e6:.3g} +/- {r.D_xx_ci * 1e6:.2g}",
                f"{r.beta_steady_deg:.1f} +/- {r.beta_steady_deg_ci:.1f}",
                f"{r.calib_phi_from_ratio_deg:.1f} +/- {r.calib_phi_from_ratio_deg_ci:.1f}"] for r in sw.itertuples()])
    doc.p("Intervals in this table are Student-t 95% over the seeds of each stroke (n in the "
          "runs column).")
    doc.p("The last two columns: the slope of the steady window, and phi from the first push and "
          "pull of each stroke. A small stroke's first push does not reach full passive failure, "
          "so its force ratio gives a smaller phi: the calibration of section 1 uses the largest "
          "stroke. The steady slope is measured over the steady window whether or not the slope "
          "has stopped rising: compare strokes over runs of the same length.")
    if creeping:
        doc.p(f"At x0 = {', '.join(f'{a * 1e3:g}' for a in creeping)} mm the mean flow of the steady window "
              f"is mostly a drift of the whole pile (|drift u| above {DRIFT_SHARE:g} of the speed): the "
              "pile still creeps, so these strokes have not reached a steady roll in this many cycles "
              "and their speeds are upper bounds on the convection. The exponents below are given "
              "over all strokes and, where at least two remain, over the strokes with a steady roll.")
    for a, g in sweep.groupby("amplitude_m"):
        for q, unit in (("speed", "m/cycle"), ("roll_flux", "m^2/cycle"), ("D_xx", "m^2/cycle")):
            doc.number(f"sweep.{q}[x0={a * 1e3:g} mm]", g[q], unit)
    answers = []
    for q, name in (("speed", "convection speed"), ("roll_flux", "roll flux")):
        fit = fits[q]
        doc.number(f"sweep.{q}_exponent", value=fit["exponent"], se=fit["exponent_err"],
                   dof=fit["points"] - 2, unit="", note="power law over all runs of the sweep")
        loc = local_exponents(sw["amplitude_m"], sw[q], sw[q + "_sem"])
        doc.p(f"{name.capitalize()}: a power law through all runs gives x0^{fit['exponent']:.2f} (SE "
              f"{fit['exponent_err']:.2f}, {fit['points'] - 2} dof); between neighbouring strokes the "
              "exponent is "
              + ", ".join(f"{r.exponent:.2f} (SE {r.exponent_err:.2f}, {r.x_from * 1e3:g} to {r.x_to * 1e3:g} mm)"
                          for r in loc.itertuples()) + ".")
        text = (f"{name} ~ x0^{fit['exponent']:.2f} (SE {fit['exponent_err']:.2f}; "
                f"{_verdict(fit['exponent'], fit['exponent_err'], (1, 2), fit['points'] - 2)})"
                if np.isfinite(fit["exponent_err"]) else
                f"{name}: too few runs for an exponent with an error ({fit['points']} points)")
        steady = sweep[~sweep["amplitude_m"].isin(creeping)]
        if creeping and steady["amplitude_m"].nunique() >= 2:
            sfit = power_law(steady["amplitude_m"], steady[q])
            line = (f"x0^{sfit['exponent']:.2f} (SE {sfit['exponent_err']:.2f}) over the strokes with a "
                    f"steady roll ({', '.join(f'{a * 1e3:g}' for a in sorted(steady['amplitude_m'].unique()))} mm; "
                    f"{_verdict(sfit['exponent'], sfit['exponent_err'], (1, 2), sfit['points'] - 2)})")
            doc.p(f"{name.capitalize()}: {line}.")
            text += f", {line}"
        answers.append(text)
    doc.p("The paper predicts an exponent of 2 at small strokes (the shear band does not move to "
          "first order in x0) and 1 at large ones. The roll flux is the largest value of the stream "
          "function, the grain area carried round the roll per cycle (the paper's j).")
    doc.number("sweep.D_xx_vs_speed_exponent", value=d_fit["exponent"], se=d_fit["exponent_err"],
               dof=d_fit["points"] - 2, unit="")
    if "peclet_flowing" in sweep and sweep["peclet_flowing"].notna().sum() >= 3:
        rows = []
        for a, g in sweep.groupby("amplitude_m"):
            doc.number(f"sweep.D_xx_flowing[x0={a * 1e3:g} mm]", g["D_xx_flowing"], "m^2/cycle")
            doc.number(f"sweep.peclet_flowing[x0={a * 1e3:g} mm]", g["peclet_flowing"], "")
            rows.append([f"{a * 1e3:g}", len(g), _pm(g["flowing_cell_share"]), _pm(g["speed_flowing"] * 1e3),
                         _pm(g["D_xx_flowing"] * 1e6), _pm(g["D_xx_static"] * 1e6), _pm(g["peclet_flowing"])])
        pe_fit = power_law(sweep["amplitude_m"], sweep["peclet_flowing"])
        doc.number("sweep.peclet_flowing_exponent", value=pe_fit["exponent"], se=pe_fit["exponent_err"],
                   dof=pe_fit["points"] - 2, unit="")
        doc.table(["x0 (mm)", "runs", "flowing share of the cells", "speed in the flow (mm/cycle)",
                   "D_xx in the flow (mm^2/cycle)", "D_xx where it does not flow", "Peclet in the flow"], rows)
        doc.p("Inside the flow only: the cells of the steady window's mean field whose mean displacement "
              "exceeds 3 standard errors (`analysis.physics.convection.flowing_cells`), D of the grains "
              "whose mean position lies in them, and the Peclet number speed x d / D_xx of that flow (d the "
              "median diameter). Over the sweep Pe ~ x0^"
              f"{pe_fit['exponent']:.2f} (SE {pe_fit['exponent_err']:.2f}; "
              f"{_verdict(pe_fit['exponent'], pe_fit['exponent_err'], (0, 1), pe_fit['points'] - 2)}): "
              "an exponent of 0 is a Peclet number independent of the stroke.")
    if "flux_wall" in sweep and sweep["flux_wall"].notna().sum() >= 2:
        boundary_flux_table(doc, sweep)
    doc.p(f"Diffusion: over the sweep's runs D_xx ~ speed^{d_fit['exponent']:.2f} (SE "
          f"{d_fit['exponent_err']:.2f}, {d_fit['points']} runs; D is the MSD slope of the "
          "displacements about the local mean flow, `analysis.physics.diffusion`). An exponent of 1 means a "
          "Peclet number v D_grain / D independent of the stroke.")
    pe = (power_law(sweep["amplitude_m"], sweep["peclet_flowing"])
          if "peclet_flowing" in sweep and sweep["peclet_flowing"].notna().sum() >= 3 else None)
    _scaling_answers(doc, sweep, fits, d_fit, pe, creeping)
    if creeping:
        answers.append(f"strokes of {', '.join(f'{a * 1e3:g}' for a in creeping)} mm still creep after "
                       f"{int(sweep['n_cycles'].min())} cycles")
    doc.finding(f"Scaling with the stroke ({sw['amplitude_m'].min() * 1e3:g} to "
                f"{sw['amplitude_m'].max() * 1e3:g} mm, x0/h0 = {sw['amplitude_m'].min() / h0:.3f} to "
                f"{sw['amplitude_m'].max() / h0:.3f}): " + "; ".join(answers)
                + (f". Diffusion against convection: D_xx ~ speed^{d_fit['exponent']:.2f} (SE "
                   f"{d_fit['exponent_err']:.2f}; a regression on a measured speed, flattened by that "
                   f"speed's own noise; {_verdict(d_fit['exponent'], d_fit['exponent_err'], (1, 2), d_fit['points'] - 2)})."
                   if np.isfinite(d_fit["exponent_err"]) else "."))


def _exponent_decision(fit: dict, targets) -> tuple[str, bool]:
    """A fitted exponent with its t interval against the alternatives `targets`, in words, and
    whether it decides between them: exactly one consistent (p >= 0.05), or none."""
    b, se, dof = fit["exponent"], fit["exponent_err"], fit["points"] - 2
    if not (np.isfinite(se) and se > 0 and dof >= 1):
        return f"too few runs for an exponent with an error ({fit['points']} points)", False
    p = {t: float(2 * stats.t.sf(abs(b - t) / se, dof)) for t in targets}
    alive = [t for t in targets if p[t] >= 0.05]
    text = (f"{b:.2f} +/- {stats.t.ppf(0.975, dof) * se:.2f} (95%, {dof} dof): "
            + (f"{alive[0]:g}, not " + ", ".join(f"{t:g} (p = {p[t]:.2g})" for t in targets if t != alive[0])
               if len(alive) == 1 else
               "neither " + " nor ".join(f"{t:g} (p = {p[t]:.2g})" for t in targets) if not alive else
               "consistent with " + " and ".join(f"{t:g} (p = {p[t]:.2g})" for t in targets)))
    return text, len(alive) <= 1


def _scaling_answers(doc: "Doc", sweep: pd.DataFrame, fits: dict, d_fit: dict, pe_fit: dict | None,
                     creeping: list) -> None:
    """Questions 2 and 3's rows of the answers: the exponents over the sweep against the paper's
    alternatives, and the runs per stroke that would decide what they leave open (the global
    exponent, and the local ones between the first and the last pair of neighbouring strokes)."""
    core = float(_core_s(sweep).median())
    strokes = np.sort(sweep["amplitude_m"].unique())
    n = "/".join(str(int((sweep["amplitude_m"] == a).sum())) for a in strokes)
    words, decided, closes = [], [], []
    for q, name in (("speed", "convection speed"), ("roll_flux", "roll flux")):
        text, ok = _exponent_decision(fits[q], (1, 2))
        words.append(f"{name} ~ x0^{text}")
        decided.append(ok)
        if not ok:
            closes.append(f"{name}, over all strokes: {close_exponent(sweep['amplitude_m'], sweep[q], core)}")
    layers = [f"{name} ~ x0^{_exponent_decision(power_law(sweep['amplitude_m'], sweep[q]), (1, 2))[0]}"
              for q, name in (("flux_wall", "down the wall"), ("flux_surface", "down the free surface"),
                              ("flux_band", "up the band")) if q in sweep and sweep[q].notna().sum() >= 3]
    if layers:
        words.append("the boundary layers' fluxes (not part of the verdict): " + ", ".join(layers))
    pairs = [(strokes[0], strokes[1])] + ([(strokes[-2], strokes[-1])] if len(strokes) > 2 else [])
    for lo, hi in pairs:
        pair = sweep[sweep["amplitude_m"].isin((lo, hi))]
        closes.append(f"the local exponent of the speed between {lo * 1e3:g} and {hi * 1e3:g} mm: "
                      + close_exponent(pair["amplitude_m"], pair["speed"], core))
    if creeping:
        words.append(f"strokes of {', '.join(f'{a * 1e3:g}' for a in creeping)} mm still creep")
    doc.answer(Answer("2. Convection against stroke: exponent 2 (small strokes) or 1?", "; ".join(words),
                      f"t on the slope of a least-squares line through log x0, log y, one point a run; n = {n} "
                      f"runs at {', '.join(f'{a * 1e3:g}' for a in strokes)} mm", all(decided), "; ".join(closes)))
    d_text, d_ok = _exponent_decision(d_fit, (1, 2))
    if pe_fit is not None:
        text, ok = _exponent_decision(pe_fit, (0, 1))
        closes = "" if ok else close_exponent(sweep["amplitude_m"], sweep["peclet_flowing"], core)
        answer = f"Peclet number in the flow ~ x0^{text}"
    else:
        ok = d_ok
        closes = "" if ok else close_exponent(sweep["speed"], sweep["D_xx"], core)
        answer = f"D_xx ~ speed^{d_text} (D over the whole pile: the flow's own D not measured)"
    doc.answer(Answer("3. Diffusion against convection: does the Peclet number grow with the stroke?",
                      answer + (f"; over the whole pile D_xx ~ speed^{d_text}" if pe_fit is not None else ""),
                      f"t on the slope of the log-log fit over the sweep's runs (n = {n} per stroke)", ok, closes))


def localisation_section(doc: "Doc", ctx: Context) -> None:
    doc.h3("Does bulk convection replace localised flow where the theory has no cyclic solution?")
    compare = ctx.ref[ctx.ref["initial_slope_deg"] == 0]
    if compare["setting"].nunique() < 2:
        return
    shares = pd.DataFrame({s: {**{f"share_{k}": g[f"share_{k}"].mean() for k in ("wall", "surface", "bulk")},
                               **{f"share_{k}_ci": _ci(g[f"share_{k}"]) for k in ("wall", "surface", "bulk")}}
                           for s, g in compare.groupby("setting", sort=False)}).T
    doc.figure(rf.regions_figure(shares), "regions.png",
               "Share of the mean flow in the wall layer, the surface layer and the bulk (steady "
               "window), per setting at the largest stroke", compare)
    compare = compare.assign(beta_drift=slope_drift(ctx.per_cycle, compare))
    rows = []
    for s, g in compare.groupby("setting", sort=False):
        mat = ctx.materials.get(g["material"].iloc[0])
        t = mat["theory"] if mat else None
        cyc = "" if t is None else ("none" if t["cyclic_reason"] else f"{t['beta_cyclic_deg']:.1f} deg")
        rows.append([s, f"{mat['phi']:.1f}" if mat else "", cyc, _pm(g["share_bulk"]),
                     _pm(g.get("bulk_flux_share", pd.Series(dtype=float))),
                     _pm(g["speed_bulk"] * 1e3), _pm(g["speed_surface"] * 1e3), _pm(g["beta_steady_deg"]),
                     _pm(g["beta_drift"])])
    doc.table(["setting", "phi (deg), calibrated", "beta_cyclic", "bulk share of the speed",
               "bulk share of the circulation", "bulk speed (mm/cycle)", "surface speed (mm/cycle)",
               "beta over the window (deg)", "beta's drift over the window (deg/cycle)"], rows)
    doc.p("beta's drift is the least-squares slope of each run's slope per cycle over its window "
          "(the cycles the flow is measured on): about 0 where the slope is steady, above 0 where the "
          "pile still steepens, as it must where the theory has no cyclic solution.")
    if ctx.base is None:
        return
    compared = [_bulk_against_base(doc, ctx, compare, high) for high in ctx.materials.values() if not high["is_base"]]
    _localisation_answer(doc, compare, [c for c in compared if c is not None])


def _domain_edge(mat) -> tuple[float, float, str]:
    """2 phi + phi_w (deg) of a calibrated material, the p of Student's t that it differs from 90
    (from phi's seeds; phi_w exact) and which side of the domain's edge that puts it on."""
    phi = pd.Series(mat["phi_values"], dtype=float).dropna()
    edge = 2 * mat["phi"] + mat["phi_w"]
    if len(phi) < 2:
        return edge, float("nan"), "not known (one seed)"
    t = (edge - 90) / (2 * _sem(phi))
    p = float(2 * stats.t.sf(abs(t), len(phi) - 1))
    side = ("outside the domain" if edge > 90 else "inside the domain") if p < 0.05 else "not known to lie on either side"
    return edge, p, side


def _localisation_answer(doc: "Doc", compare: pd.DataFrame, compared: list) -> None:
    """Question 4's row of the answers: settled where a setting known (at 95%) to lie outside the
    domain of the cyclic solution has a bulk share of the circulation that differs from the base's;
    otherwise what is missing: such a setting (the calibration seeds that would place one), or the
    runs per ensemble to resolve the flux shares."""
    if not compared:
        return
    words, closes, settled, sides = [], [], False, []
    for c in compared:
        high = c["high"]
        edge, p_edge, side = _domain_edge(high)
        sides.append(side)
        text = (f"{high['setting']}: 2 phi + phi_w = {edge:.0f} deg ({side}"
                + (f", p = {p_edge:.2g} against 90" if np.isfinite(p_edge) else "") + ")")
        if c["flux"] is not None:
            fa, fb, ft = c["flux"]
            text += (f", bulk share of the circulation {_pm(fb)} against {_pm(fa)} at the base "
                     f"(Welch p = {ft.pvalue:.2g})")
            settled |= side == "outside the domain" and ft.pvalue < 0.05
            if not ft.pvalue < 0.05:
                core = float(_core_s(compare[compare["setting"] == high["setting"]]).median())
                closes.append(f"{high['setting']}, the bulk share: "
                              + close_difference([fa, fb], float(fb.mean() - fa.mean()), core))
        words.append(text)
        if side == "not known to lie on either side":
            phi = pd.Series(high["phi_values"], dtype=float).dropna()
            need = runs_for_difference(float(phi.std(ddof=1)), abs((90 - high["phi_w"]) / 2 - high["phi"]))
            closes.append(f"{high['setting']}, its side of the edge: phi {high['phi']:.1f} deg against the edge's "
                          f"{(90 - high['phi_w']) / 2:.1f} at SD {phi.std(ddof=1):.2g} needs {need} one-cycle "
                          "calibration seeds (or a rougher setting farther outside)")
    if "outside the domain" not in sides:
        closes.insert(0, "a setting known (at 95%) to lie outside the domain of the cyclic solution: none measured yet")
    doc.answer(Answer("4. Bulk flow where the theory has no cyclic solution?", "; ".join(words),
                      "the side of 2 phi + phi_w = 90 deg by t on phi's seeds; bulk share of the circulation "
                      "by Welch's t against the base at the same stroke", settled, "; ".join(closes)))


def _material_tag(mat) -> str:
    """The .json key of a material: `base`, or `material[<setting>]` for each other one."""
    return "base" if mat["is_base"] else f"material[{mat['setting']}]"


def _bulk_against_base(doc: "Doc", ctx: Context, compare: pd.DataFrame, high) -> dict | None:
    """The bulk share of `high`'s runs against the base's: its paragraph and finding; returns
    {"high", "flux": (base's, high's, Welch) or None} for the answers (None without 2 runs a side)."""
    def sides(col):
        """`col` of the base's runs and of `high`'s, each without NaN (empty where it is not measured)."""
        return tuple(compare.loc[compare["setting"] == m["setting"]].get(col, pd.Series(dtype=float)).dropna()
                     for m in (ctx.base, high))

    a, b = sides("share_bulk")
    if len(a) < 2 or len(b) < 2:
        return None
    tag = _material_tag(high)
    test = stats.ttest_ind(b, a, equal_var=False)
    doc.number("share_bulk.base", a, "")
    doc.number(f"share_bulk.{tag}", b, "", welch_t=float(test.statistic), p_value=float(test.pvalue))
    t = high["theory"]
    edge = 2 * high["phi"] + high["phi_w"]
    domain = (f"2 phi + phi_w = {edge:.0f} deg, " + ("outside the domain of the cyclic solution"
                                                    if t and t["cyclic_reason"] else
                                                    f"{90 - edge:.0f} deg inside the domain of the cyclic solution"))
    text = (f"Bulk share at phi = {_angle(high)} deg, phi_w = "
            f"{high['phi_w']:g} deg ({high['setting']}; {domain}): {_pm(b)}, against {_pm(a)} at phi = "
            f"{ctx.base['phi']:.1f} deg (Welch t = {test.statistic:.2f}, p = {test.pvalue:.2g}, "
            f"{len(b)} and {len(a)} runs).")
    fa, fb = sides("bulk_flux_share")
    flux = None
    if len(fa) >= 2 and len(fb) >= 2:
        ft = stats.ttest_ind(fb, fa, equal_var=False)
        flux = (fa, fb, ft)
        doc.number("bulk_flux_share.base", fa, "")
        doc.number(f"bulk_flux_share.{tag}", fb, "", welch_t=float(ft.statistic), p_value=float(ft.pvalue))
        text += (f" Counted as flux (the share of the circulation leaving the boundary layers): {_pm(fb)} "
                 f"against {_pm(fa)} (Welch t = {ft.statistic:.2f}, p = {ft.pvalue:.2g}).")
    da, db = sides("beta_drift")
    if len(db) >= 2:
        zero = stats.ttest_1samp(db, 0.0)
        doc.number(f"beta_drift.{tag}", db, "deg/cycle", t=float(zero.statistic), p_value=float(zero.pvalue))
        doc.number("beta_drift.base", da, "deg/cycle")
        text += (f" Its slope drifts by {_pm(db)} deg/cycle over the window (t against 0: p = {zero.pvalue:.2g}), "
                 f"against {_pm(da)} at the base: " + ("still steepening" if zero.pvalue < 0.05 and db.mean() > 0
                                                       else "no drift resolved") + ".")
    doc.p(text)
    doc.finding("Localised or bulk flow: " + text)
    return {"high": high, "flux": flux}


def slope_drift(per_cycle: dict, runs: pd.DataFrame) -> pd.Series:
    """Each run's drift of its slope over its window (deg/cycle, index as `runs`): the least-squares
    slope of beta per cycle from the run's `steady_from_cycle` on; NaN under 3 cycles."""
    def drift(r):
        b = per_cycle[r["run_id"]]["beta_deg"]
        w = b[b.index >= r["steady_from_cycle"]].dropna()
        return float(stats.linregress(w.index.to_numpy(float), w.to_numpy(float)).slope) if len(w) >= 3 else np.nan
    return runs.apply(drift, axis=1) if len(runs) else pd.Series(dtype=float)


# per-run columns of the report: name, unit, and the factor from SI to that unit
OBSERVABLES = {
    "n_cycles": ("cycles run", "", 1.0),
    "beta_steady_deg": ("steady slope", "deg", 1.0),
    "alpha_push_deg": ("failure angle of the push", "deg", 1.0),
    "alpha_pull_deg": ("failure angle of the pull", "deg", 1.0),
    "P_max_rel_steady": ("peak push force, steady", "rho g h0^2/2 L", 1.0),
    "speed": ("convection speed", "mm/cycle", 1e3),
    "roll_flux": ("roll flux", "mm^2/cycle", 1e6),
    "flux_wall": ("flux down the wall", "mm^2/cycle", 1e6),
    "flux_surface": ("flux down the free surface", "mm^2/cycle", 1e6),
    "flux_band": ("flux up the band", "mm^2/cycle", 1e6),
    "bulk_flux_share": ("bulk share of the circulation", "", 1.0),
    "D_xx": ("D_xx", "mm^2/cycle", 1e6),
    "peclet_flowing": ("Peclet number in the flow", "", 1.0),
}
# the lid's observables, each compared as a ratio (of a magnitude, through its log) or a difference
LID_OBSERVABLES = (("speed", True), ("roll_flux", True), ("beta_steady_deg", False),
                   ("alpha_push_deg", False), ("alpha_pull_deg", False), ("P_max_rel_steady", True))


def lid_comparison(free: pd.DataFrame, lid: pd.DataFrame, confidence: float = 0.95) -> pd.DataFrame:
    """Each of LID_OBSERVABLES with and without a lid: both ensembles, and the lid's effect with
    Welch's t interval, as a ratio lid / free (from the difference of the logs) where the
    observable is a positive magnitude, as a difference lid - free otherwise; NaN where an
    ensemble has fewer than 2 runs (or a magnitude is not positive). `p_holm`: the p-values
    adjusted (Holm) for testing every observable of the table at once."""
    rows = []
    for col, as_ratio in LID_OBSERVABLES:
        if col not in free or col not in lid:
            continue
        name, unit, scale = OBSERVABLES[col]
        a = pd.to_numeric(free[col], errors="coerce").dropna().to_numpy() * scale
        b = pd.to_numeric(lid[col], errors="coerce").dropna().to_numpy() * scale
        row = {"observable": name, "column": col, "unit": unit, "free": a, "lid": b, "as_ratio": as_ratio,
               "effect": np.nan, "low": np.nan, "high": np.nan, "p": np.nan, "t": np.nan}
        ratio_ok = as_ratio and len(a) and len(b) and (a > 0).all() and (b > 0).all()
        if len(a) >= 2 and len(b) >= 2 and (ratio_ok or not as_ratio):
            x, y = (np.log(a), np.log(b)) if as_ratio else (a, b)
            test = stats.ttest_ind(y, x, equal_var=False)
            ci = test.confidence_interval(confidence)
            back = np.exp if as_ratio else (lambda v: v)
            diff = float(y.mean() - x.mean())
            row.update(effect=float(back(diff)), low=float(back(ci.low)), high=float(back(ci.high)),
                       p=float(test.pvalue), t=float(test.statistic))
        rows.append(row)
    table = pd.DataFrame(rows)
    table["p_holm"] = np.nan
    tested = table["p"].notna() if len(table) else pd.Series(dtype=bool)
    if tested.any():
        from statsmodels.stats.multitest import multipletests

        table.loc[tested, "p_holm"] = multipletests(table.loc[tested, "p"], method="holm")[1]
    return table


def _lid_answer(doc: "Doc", kg: float, table: pd.DataFrame, core_s_per_run: float) -> None:
    """Question 5's row of the answers for one lid mass: settled where an observable of the table
    changes with the lid over all its tests (Holm p < 0.05); otherwise the runs per ensemble that
    would resolve the convection speed's ratio these runs show."""
    tested = table[table["p"].notna()]
    if tested.empty:
        return
    changed = tested[tested["p_holm"] < 0.05]
    words = "; ".join(f"{r.observable} {'x %.2f (%.2f to %.2f)' % (r.effect, r.low, r.high) if r.as_ratio else '%+.2g (%.2g to %.2g)' % (r.effect, r.low, r.high)}"
                      for r in tested.itertuples() if r.column in ("speed", "beta_steady_deg"))
    closes = ""
    speed = tested[tested["column"] == "speed"]
    if changed.empty and len(speed):
        r = speed.iloc[0]
        closes = "the speed's ratio: " + close_difference([np.log(r["free"]), np.log(r["lid"])], float(np.log(r["effect"])),
                                                          core_s_per_run)
    doc.answer(Answer(f"5. The lid ({kg * 1e3:g} g): does it slow the flow and flatten the slope?",
                      (f"changes {', '.join(changed['observable'])}" if len(changed) else "no change resolved")
                      + f" ({words}, 95%)",
                      f"Welch's t per observable, Holm over the table's {len(tested)} tests; n = "
                      f"{len(speed.iloc[0]['lid']) if len(speed) else '?'} with the lid, "
                      f"{len(speed.iloc[0]['free']) if len(speed) else '?'} free", not changed.empty, closes))


def lid_section(doc: "Doc", ctx: Context) -> None:
    doc.h3("What does a lid change?")
    ref = ctx.ref
    lids = ref[(ref["lid_kg"] > 0) & ref["base_material"] & (ref["initial_slope_deg"] == 0)]
    free = ctx.ref_flat
    if lids.empty or free.empty:
        return
    findings = []
    for kg, g in lids.groupby("lid_kg"):
        table = lid_comparison(free, g)
        rows = []
        for r in table.itertuples():
            effect = ("n/a" if not np.isfinite(r.effect) else
                      f"x {r.effect:.2f} ({r.low:.2f} to {r.high:.2f})" if r.as_ratio else
                      f"{r.effect:+.1f} ({r.low:+.1f} to {r.high:+.1f})")
            rows.append([r.observable, r.unit, _pm(r.free), _pm(r.lid), effect,
                         f"{r.p:.2g}" if np.isfinite(r.p) else "n/a",
                         f"{r.p_holm:.2g}" if np.isfinite(r.p_holm) else "n/a"])
            doc.number(f"lid[{kg * 1e3:g} g].{r.column}", r.lid, r.unit, setting=g["setting"].iloc[0])
            if np.isfinite(r.effect):
                doc.number(f"lid[{kg * 1e3:g} g].{r.column}_effect", value=r.effect, low=r.low, high=r.high,
                           p_value=r.p, p_holm=r.p_holm, n_free=len(r.free), n_lid=len(r.lid),
                           unit="ratio lid/free" if r.as_ratio else r.unit)
        doc.table(["observable", "unit", f"free ({free['setting'].iloc[0]})", f"lid of {kg * 1e3:g} g",
                   "effect of the lid (95%)", "Welch p", "Holm p (over the table)"], rows)

        def effect(r):
            return f"{r.observable} {'x %.2f' % r.effect if r.as_ratio else '%+.1f deg' % r.effect}"

        decided = [f"{effect(r)} (Holm p = {r.p_holm:.2g})" for r in table.itertuples() if r.p_holm < 0.05]
        alone = [f"{effect(r)} (p = {r.p:.2g}, Holm p = {r.p_holm:.2g})" for r in table.itertuples()
                 if r.p < 0.05 <= r.p_holm]
        open_ = [r.observable for r in table.itertuples() if not r.p < 0.05]
        n_tests = int(table["p"].notna().sum())
        if n_tests == 0:
            findings.append(f"a lid of {kg * 1e3:g} g ({len(g)} runs against {len(free)} free): not tested "
                            "(a test needs 2 runs on each side)")
            continue
        _lid_answer(doc, kg, table, float(_core_s(g).median()))
        findings.append(f"a lid of {kg * 1e3:g} g ({len(g)} runs against {len(free)} free): "
                        + (("changes " + ", ".join(decided)) if decided else "no change resolved over the table")
                        + (f"; p < 0.05 on its own but not over the {n_tests} tests: "
                           + ", ".join(alone) if alone else "")
                        + (f"; not resolved: {', '.join(open_)}" if open_ else ""))
    doc.p("With and without the lid at the same stroke and start, Student-t 95% over seeds (n in each "
          "cell). The effect is the ratio lid / free of the ensemble means of the logs where the "
          "observable is a magnitude, the difference of the means otherwise; both with Welch's "
          "interval and p, and p adjusted (Holm) for the table's tests together. The paper (section 5) reports that a lid of a few grams makes the failure "
          "zone and the free surface less steep and slows the flow.")
    doc.figure(rf.slope_starts_figure({"free": _slopes(ctx, free),
                                       **{f"lid {kg * 1e3:g} g": _slopes(ctx, g) for kg, g in lids.groupby("lid_kg")}},
                                      None, {}), "lid_slopes.png",
               "Free-surface slope near the wall per cycle, with and without the lid (mean +/- SD)",
               pd.concat([free, lids]))
    doc.finding("The lid: " + "; ".join(findings) + ".")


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


def _slopes(ctx: Context, runs: pd.DataFrame) -> pd.DataFrame:
    """The slope per cycle (index cycle) of each run (a column per run id)."""
    return pd.DataFrame({rid: ctx.per_cycle[rid]["beta_deg"] for rid in runs["run_id"]})


def _core_s(runs: pd.DataFrame) -> pd.Series:
    """Core-seconds per run over all its attempts (`core_s`), the last attempt's wall time for
    runs measured without it."""
    wall = pd.to_numeric(runs["wall_s"], errors="coerce")
    if "core_s" not in runs:
        return wall
    return pd.to_numeric(runs["core_s"], errors="coerce").fillna(wall)


def _phi_w_sensitivity(mat) -> float:
    """|beta_cyclic(phi, phi_w + 5) - beta_cyclic(phi, phi_w - 5)| / 2, deg."""
    betas = []
    for dw in (-5.0, 5.0):
        try:
            betas.append(predict(mat["phi"], max(mat["phi_w"] + dw, 0.0))["beta_cyclic_deg"])
        except InvalidParameter:
            return float("nan")
    return abs(betas[1] - betas[0]) / 2 if None not in betas else float("nan")


def _starts(ctx: Context) -> pd.DataFrame:
    ref = ctx.ref
    return ref[ref["base_material"] & (ref["lid_kg"] == 0)]


# ---------------------------------------------------------------------------------------------
def boundary_flux_table(doc: "Doc", sweep: pd.DataFrame) -> None:
    """Per stroke: the flux in the wall, surface and band layers and the share of the circulation
    that passes through the bulk (`analysis.physics.fluxes`), with the local exponents of the
    layer fluxes between neighbouring strokes."""
    names = {"wall": "down the wall", "surface": "down the free surface", "band": "up the band"}
    rows = []
    for a, g in sweep.groupby("amplitude_m"):
        rows.append([f"{a * 1e3:g}", int(g["flux_wall"].notna().sum()), _pm(g["roll_flux"] * 1e6),
                     *(_pm(g[f"flux_{b}"] * 1e6) for b in names), _pm(g["bulk_flux_share"]),
                     _pm(g["flux_band_net"] * 1e6)])
        for b in names:
            doc.number(f"sweep.flux_{b}[x0={a * 1e3:g} mm]", g[f"flux_{b}"], "m^2/cycle")
        doc.number(f"sweep.bulk_flux_share[x0={a * 1e3:g} mm]", g["bulk_flux_share"], "")
    doc.table(["x0 (mm)", "runs with a roll", "roll flux (mm^2/cycle)",
               *(f"{n} (mm^2/cycle)" for n in names.values()), "bulk share of the circulation",
               "net across the band's section (mm^2/cycle)"], rows)
    agg = sweep.groupby("amplitude_m")[[f"flux_{b}" for b in names]].agg(["mean", "sem"])
    parts = []
    for b, n in names.items():
        m = agg[(f"flux_{b}", "mean")]
        loc = local_exponents(m.index, m.to_numpy(), agg[(f"flux_{b}", "sem")].to_numpy()).dropna()
        if len(loc):
            parts.append(f"{n}: " + ", ".join(f"{r.exponent:.2f} (SE {r.exponent_err:.2f}, {r.x_from * 1e3:g} to "
                                              f"{r.x_to * 1e3:g} mm)" for r in loc.itertuples()))
    doc.p("The flux the paper's three localised flows carry, counted from the grains' displacements per "
          "cycle over the steady window through a section of each boundary layer (3 D thick): at half "
          "the height at the wall, halfway between the wall and the band's top under the free surface, "
          "and across the band at its middle (`analysis.physics.fluxes`; > 0 in the paper's sense, "
          "< 0 where the layer's grains go the other way). A run counts when its three sections carry "
          "more flux of the paper's sense than against it; the bulk share is 1 - "
          "max(smallest layer flux, 0) / the largest section flux, the share of the circulation whose "
          "streamlines leave the layers somewhere round the loop. The band's section runs from the static "
          "zone to the free surface, so a steady roll crosses it net 0; its net flux (< 0: toward the "
          "wall) is what the window is short of steady, to compare with the layer fluxes."
          + (" Local exponents of the layer fluxes between neighbouring strokes: " + "; ".join(parts) + "."
             if parts else ""))


# numbers as text

def _sem(values) -> float:
    v = pd.Series(values, dtype=float).dropna()
    return float(v.std(ddof=1) / math.sqrt(len(v))) if len(v) > 1 else float("nan")


def _ci(values) -> float:
    """Half-width of the Student-t 95% interval of the mean (n - 1 degrees of freedom)."""
    v = pd.Series(values, dtype=float).dropna()
    return t_interval(v).half_width if len(v) > 1 else float("nan")


def _pm(values) -> str:
    """mean +/- the half-width of its Student-t 95% interval, with n."""
    v = pd.Series(values, dtype=float).dropna()
    if v.empty:
        return "n/a"
    if len(v) == 1:
        return f"{v.iloc[0]:.3g} (n = 1)"
    ci = t_interval(v)
    return f"{ci.mean:.3g} +/- {ci.half_width:.2g} (n = {ci.n})"


def _angle(mat) -> str:
    """A calibrated phi with its t interval, or alone (one run)."""
    return _pm(mat["phi_values"]) if len(mat["phi_values"]) else f"{mat['phi']:.1f}"


def _num(d, key, digits) -> str:
    return "" if d is None or d.get(key) is None else f"{d[key]:.{digits}f}"


def _negative(values) -> str:
    v = pd.Series(values, dtype=float).dropna()
    return f"{int((v < 0).sum())} of {len(v)}"


def _against(values, target, target_sd=0.0) -> str:
    """How far an ensemble mean is from a theory value with its own standard uncertainty: the
    difference, in combined SDs, with the two-sided p of Student's t (n - 1 dof)."""
    v = pd.Series(values, dtype=float).dropna()
    if len(v) < 2 or not np.isfinite(target_sd):
        return f"{v.mean() - target:+.1f} deg from it, n = {len(v)}: not settled"
    c = compare_to_theory(v, target, target_sd)
    verdict = "differs" if c.p_value < 0.05 else "not distinguishable"
    return (f"{c.difference:+.1f} deg = {c.n_sd:.1f} combined SD, p = {c.p_value:.2g} with n = {c.n}: "
            f"{verdict}")


def _verdict(value, err, targets, dof) -> str:
    """Which target exponents a fitted one (standard error `err`, `dof` degrees of freedom)
    excludes at 95%: two-sided Student-t p-values."""
    if not (np.isfinite(value) and np.isfinite(err) and err > 0 and dof >= 1):
        return "no error estimate"
    parts = []
    for t in targets:
        p = float(2 * stats.t.sf(abs(value - t) / err, dof))
        parts.append(f"{'excludes' if p < 0.05 else 'consistent with'} {t} (p = {p:.2g})")
    return ", ".join(parts) + f", {dof} dof"


# ---------------------------------------------------------------------------------------------
# the document

class Doc:
    """Markdown lines, the summary's findings, and figures with their provenance."""

    def __init__(self, m: Measured, fig_dir: Path, doc_dir: Path):
        self.m, self.fig_dir, self.lines, self.findings, self.numbers = m, fig_dir, [], [], []
        self.answers: list[Answer] = []
        self.rel = os.path.relpath(fig_dir, doc_dir)

    def h1(self, text):
        self.lines += [f"# {text}", ""]

    def h2(self, text):
        self.lines += [f"## {text}", ""]

    def h3(self, text):
        self.lines += [f"### {text}", ""]

    def p(self, text):
        self.lines += [text, ""]

    def finding(self, text):
        self.findings.append(text)

    def answer(self, answer: Answer):
        self.answers.append(answer)

    def number(self, key: str, values=None, unit: str = "", *, value=None, sd=None, se=None, dof=None,
               n=None, note=None, **extra):
        """A headline number for the .json summary: from an ensemble's `values` (mean, Student-t
        95% half-width, n), or a single `value` with its standard uncertainty `sd` or a fit's
        standard error `se` with `dof` degrees of freedom (the 95% half-width from t)."""
        entry = {"key": key, "unit": unit}
        if values is not None:
            v = pd.Series(values, dtype=float).dropna()
            entry["n"] = len(v)
            entry["mean"] = float(v.mean()) if len(v) else None
            entry["ci95_half_width"] = t_interval(v).half_width if len(v) > 1 else None
            entry["values"] = v.tolist()
        else:
            entry["value"] = value
            if sd is not None:
                entry["sd"] = sd
            if se is not None:
                entry["se"] = se
                entry["dof"] = dof
                entry["ci95_half_width"] = (float(stats.t.ppf(0.975, dof)) * se
                                            if dof is not None and dof >= 1 and np.isfinite(se) else None)
            if n is not None:
                entry["n"] = n
        if note:
            entry["note"] = note
        entry.update(extra)
        self.numbers.append(entry)

    def table(self, header, rows):
        self.lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        self.lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
        self.lines.append("")

    def caption(self, runs: pd.DataFrame):
        self.lines += [self.provenance(runs), ""]

    def figure(self, fig, name: str, title: str, runs: pd.DataFrame):
        self.fig_dir.mkdir(parents=True, exist_ok=True)
        path = self.fig_dir / name
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=120)
        self.lines += [f"![{title}]({self.rel}/{name})", "", f"*{title}.* {self.provenance(runs)}", ""]

    def provenance(self, runs: pd.DataFrame) -> str:
        core = _core_s(runs)
        return (f"Runs: {len(runs)} ({', '.join(dict.fromkeys(runs['setting']))}; folders under "
                f"`{self.m.run_folders}/`). Model: {'; '.join(sorted(set(runs['model'])))}. Error: "
                "Student-t 95% over seeds, n stated; model error in speed-vs-error.md. Cost: "
                f"{core.sum():.0f} core-s of LIGGGHTS in all, median {core.median():.0f} core-s per run.")

    def runs_table(self):
        rows = []
        for setting, g in self.m.runs.groupby("setting", sort=False):
            wall = _core_s(g)
            band_i = pd.to_numeric(g.get("inertial_number_band_median", pd.Series(dtype=float)), errors="coerce")
            psi6 = pd.to_numeric(g.get("psi6_mean", pd.Series(dtype=float)), errors="coerce")
            psi6_max = pd.to_numeric(g.get("psi6_mean_max", pd.Series(dtype=float)), errors="coerce")
            needs = pd.to_numeric(g.get("wedge_needs_m", pd.Series(dtype=float)), errors="coerce")
            box = (f"{g['length_m'].iloc[0]:.3g} / {needs.iloc[0]:.3g}"
                   if "length_m" in g and needs.notna().any() else "n/a")
            rows.append([setting, len(g), int(g["n_grains"].median()), int(g["n_cycles"].iloc[0]),
                         int(g["steady_from_cycle"].iloc[0]), f"{wall.median():.0f}",
                         f"{pd.to_numeric(g['particle_steps_per_s']).median():.2g}", g["model"].iloc[0],
                         f"{band_i.median():.2g}" if band_i.notna().any() else "n/a",
                         f"{psi6.median():.2f} ({psi6_max.max():.2f})" if psi6.notna().any() else "n/a", box])
        self.h2("The runs")
        self.table(["setting", "runs", "grains", "cycles", "steady from cycle", "median core-s (all attempts)",
                    "particle-steps/s", "model", "inertial number in the band (median)",
                    "psi6, last frame: median (largest over the run)", "box / cyclic wedge needs (m)"], rows)
        self.p("psi6 is the mean over grains of the local hexatic order |psi6| (freud; 1 for a "
               "triangular lattice; the one-size lattice fill crystallised to 0.64-0.72); the box is the "
               "pile's length from the wall's rest position, the wedge's need is the stroke plus the "
               "reach of the Coulomb plane at alpha_cyclic to the surface at beta_cyclic for the "
               "scene's stated bulk friction (`liggghts_driver.flows.box`).")
        if self.m.missing:
            self.p(f"Not measured (not finished): {len(self.m.missing)} runs: "
                   + ", ".join(f"`{r}`" for r in self.m.missing[:12]) + (" ..." if len(self.m.missing) > 12 else ""))

    def answers_table(self) -> list[str]:
        """The answers as Markdown lines: a table, one row a question, and how to read it."""
        cells = [[c.replace("|", "/") for c in a.row()] for a in self.answers]
        return (["## The answers", "",
                 "Each of the paper's open questions this study's runs bear on: what they say, the test that "
                 "decides it, and where it stays open, the runs that would close it: the runs per ensemble "
                 "for which a two-sided test at 5% resolves the difference these runs show with 80% power "
                 "at their pooled spread (`analysis.reports.answers`), costed at the median core-seconds of "
                 "the runs concerned. A difference these runs show is itself uncertain: the runs it asks "
                 "for are what a real difference of that size would need.", "",
                 "| " + " | ".join(ANSWER_HEADER) + " |", "|" + "---|" * len(ANSWER_HEADER)]
                + ["| " + " | ".join(r) + " |" for r in cells] + [""])

    def write(self, path: Path):
        summary = [f"- {f}" for f in self.findings] or ["- (no section had the runs it needs)"]
        i = self.lines.index(SUMMARY_MARK)
        lines = self.lines[:i] + summary + self.lines[i + 1:]
        if self.answers:
            j = lines.index("## Summary")
            lines[j:j] = self.answers_table()
        path.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(path, "\n".join(lines).rstrip() + "\n")
        summary = {"report": path.name, "study": self.m.study_name, "study_file": self.m.study_file,
                   "results": self.m.results, "runs_measured": len(self.m.runs),
                   "runs_missing": len(self.m.missing), "intervals": "Student-t 95%, n - 1 dof (ensembles)",
                   "answers": [a.as_dict() for a in self.answers], "findings": self.findings,
                   "numbers": self.numbers}
        write_text_atomic(path.with_suffix(".json"), json.dumps(jsonable(summary), indent=1) + "\n")
