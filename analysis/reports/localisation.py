"""Question 4 of the reproduction report, whether bulk convection replaces localised flow where the
theory has no cyclic solution: `localisation_section` compares each other material's bulk share of
the flow and of the circulation, and its slope's drift, with the base's at the largest stroke,
places it on its side of the domain's edge 2 phi + phi_w = 90 deg, and writes the question's
answer. `slope_drift`, each run's drift of its slope over its window, serves question 1 and the
scale check too.
"""
from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import stats

from analysis.physics.design import runs_for_difference
from analysis.reports.answers import Answer, calibration_seeds, close_difference
from analysis.reports.context import Context, _core_s, _sem
from analysis.reports.document import Doc, _angle, _ci, _material_tag, _pm
from analysis.views import reproduction as rf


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
    trend = toward_the_edge(compare, ctx.materials)
    if not trend.empty:
        doc.p("Toward the edge, one point a run (flat, free, wall-driven runs at the largest stroke), against its "
              "setting's 2 phi + phi_w from the calibrated phi: " + _trend_words(trend) + ". The settings differ in "
              "more than phi (box length, face, rolling resistance, cycles run), so a trend here is the settings', not "
              "phi's alone.")
        for r in trend.itertuples():
            doc.number(f"toward_the_edge.{r.observable}", value=r.per_10_deg, sd=r.se, unit="per 10 deg",
                       p_value=r.p, n=r.n)
        free = compare[(compare["lid_kg"] == 0) & (compare["drive"] == "wall")]
        intervals = {c["high"]["setting"]: c["edge"][3] for c in compared if c is not None}
        intervals[ctx.base["setting"]] = _domain_edge(ctx.base)[3]
        doc.figure(rf.edge_figure(free.assign(edge_deg=_edge_of(free, ctx.materials)), trend, intervals),
                   "toward_the_edge.png",
                   "The bulk shares of the circulation and of the speed, one point a run, against its setting's "
                   "2 phi + phi_w (the bar: its 95% interval from the calibration seeds), with the least-squares "
                   "line; the domain of the cyclic solution ends at 90 deg", free)
    compared = [c for c in compared if c is not None]
    probed = [_probe(doc, probe) for probe in ctx.probes.values()]
    _localisation_answer(doc, compare, compared, trend, probed, _run_plan(ctx, compare, compared))


EDGE_OBSERVABLES = (("bulk_flux_share", "bulk share of the circulation", ""),
                    ("share_bulk", "bulk share of the speed", ""),
                    ("beta_drift", "slope drift", " deg/cycle"))


def toward_the_edge(runs: pd.DataFrame, materials: dict) -> pd.DataFrame:
    """Least-squares lines of each run's bulk shares and slope drift against the 2 phi + phi_w
    (deg) of its material (`materials[...]["phi"]`, `["phi_w"]`), over the free, wall-driven runs:
    per observable its slope per 10 deg with SE, the t test's p against 0 (n - 2 dof), Kendall's
    tau-b with its p (a rank test, which a measure at its ceiling or a bent trend does not mislead),
    n and the settings it spans; only where the runs span 3 settings and 4 runs."""
    runs = runs[(runs["lid_kg"] == 0) & (runs["drive"] == "wall")]
    edge = _edge_of(runs, materials)
    rows = []
    for col, name, unit in EDGE_OBSERVABLES:
        if col not in runs:
            continue
        ok = edge.notna() & runs[col].notna()
        x, y = edge[ok].to_numpy(float), runs.loc[ok, col].to_numpy(float)
        if len(np.unique(x)) < 3 or len(x) < 4:
            continue
        fit = stats.linregress(x, y)
        rank = stats.kendalltau(x, y)   # tau-b: the ties of runs at one setting, or at the ceiling
        # the circulation's share is 1 wherever a layer carries none of the paper's sense: a ceiling
        ceiling = int(np.sum(y >= 1.0)) if col == "bulk_flux_share" else 0
        rows.append({"observable": col, "name": name, "unit": unit, "per_10_deg": 10 * fit.slope, "at_ceiling": ceiling,
                     "intercept": float(fit.intercept),
                     "se": 10 * fit.stderr, "p": float(fit.pvalue), "tau": float(rank.statistic),
                     "tau_p": float(rank.pvalue), "n": int(len(x)),
                     "settings": int(runs.loc[ok, "material"].nunique()),
                     "span_deg": (float(x.min()), float(x.max()))})
    return pd.DataFrame(rows)


def _edge_of(runs: pd.DataFrame, materials: dict) -> pd.Series:
    """2 phi + phi_w (deg) of each run's material; NaN for a material not calibrated."""
    return runs["material"].map(lambda m: 2 * materials[m]["phi"] + materials[m]["phi_w"] if m in materials else np.nan)


def _trend_words(trend: pd.DataFrame) -> str:
    return "; ".join(f"{r.name} {r.per_10_deg:+.3g} +/- {r.se:.2g}{r.unit} per 10 deg (SE; p = {r.p:.2g} against no trend, "
                     f"Kendall's tau-b {r.tau:+.2f} with p = {r.tau_p:.2g}, "
                     f"{r.n} runs of {r.settings} settings, {r.span_deg[0]:.0f} to {r.span_deg[1]:.0f} deg"
                     + (f"; {r.at_ceiling} at the measure's ceiling 1, where a layer carries none of the paper's "
                        "sense" if r.at_ceiling else "") + ")"
                     for r in trend.itertuples())


def _domain_edge(mat) -> tuple[float, float, str, float]:
    """2 phi + phi_w (deg) of a calibrated material, the p of Student's t that it differs from 90
    (from phi's seeds; phi_w exact), which side of the domain's edge that puts it on, and the
    half-width of its 95% interval (deg; NaN with one seed)."""
    phi = pd.Series(mat["phi_values"], dtype=float).dropna()
    edge = 2 * mat["phi"] + mat["phi_w"]
    if len(phi) < 2:
        return edge, float("nan"), "not known (one seed)", float("nan")
    t = (edge - 90) / (2 * _sem(phi))
    p = float(2 * stats.t.sf(abs(t), len(phi) - 1))
    side = ("outside the domain" if edge > 90 else "inside the domain") if p < 0.05 else "not known to lie on either side"
    return edge, p, side, float(stats.t.ppf(0.975, len(phi) - 1) * 2 * _sem(phi))


def _edge_interval(edge: float, half_width: float) -> str:
    return f" ({edge - half_width:.1f} to {edge + half_width:.1f}, 95%)" if np.isfinite(half_width) else ""


def _probe(doc: "Doc", probe: dict) -> dict:
    """A calibrated setting without runs (`Context.probes`): its paragraph, its 2 phi + phi_w in
    the .json, and {"high", "edge": `_domain_edge`} for the answer."""
    edge, p_edge, side, half = _domain_edge(probe)
    doc.number(f"domain_edge.{_material_tag(probe)}", value=edge, n=len(probe["phi_values"]),
               ci95_half_width=half if np.isfinite(half) else None, unit="deg",
               p_value=p_edge if np.isfinite(p_edge) else None, note="calibration only, no runs")
    doc.p(f"Calibrated, not yet run: {probe['setting']}: phi = {_angle(probe)} deg from its calibration "
          f"seeds ({probe['source']}), phi_w = {probe['phi_w']:g} deg; 2 phi + phi_w = {edge:.1f}"
          f"{_edge_interval(edge, half)} deg, {side}" + (f" (p = {p_edge:.2g} against 90)" if np.isfinite(p_edge) else "")
          + "." + _joint_words(probe.get("joint")) + " Its bulk share of the circulation needs runs of its own.")
    return {"high": probe, "edge": (edge, p_edge, side, half)}


def _joint_words(joint: dict | None) -> str:
    """The joint fit of phi and phi_w to a setting's seeds in words: the wall friction its wall
    mobilises, against the contact value the edge takes ("" without a fit that has uncertainties)."""
    if joint is None:
        return ""
    if joint["at_bound"]:
        return (f" Fitted jointly to the same seeds' forces, the angles run to the fit's bound (phi = "
                f"{joint['phi_deg']:.1f}, phi_w = {joint['phi_w_deg']:.1f} deg, n = {joint['n']}): these forces do "
                "not tell the wall friction apart.")
    if joint["phi_sd_deg"] is None:
        return ""
    return (f" Fitted jointly to the same seeds' forces, phi = {joint['phi_deg']:.1f} +/- {joint['phi_sd_deg']:.1f} and "
            f"phi_w = {joint['phi_w_deg']:.1f} +/- {joint['phi_w_sd_deg']:.1f} deg (standard uncertainties, n = "
            f"{joint['n']}), so 2 phi + phi_w = {2 * joint['phi_deg'] + joint['phi_w_deg']:.1f} deg.")


def _run_plan(ctx: Context, compare: pd.DataFrame, compared: list) -> tuple[int, int] | None:
    """(runs, cycles) a setting's own ensemble takes to be compared as the others were: the fewest
    runs of a setting whose bulk share of the circulation differed from the base's (Welch p < 0.05),
    and the median cycles its runs ran; None where none differed."""
    resolved = [c for c in compared if c["flux"] is not None and c["flux"][2].pvalue < 0.05]
    if not resolved:
        return None
    best = min(resolved, key=lambda c: len(c["flux"][1]))
    ids = compare.loc[compare["setting"] == best["high"]["setting"], "run_id"]
    return len(best["flux"][1]), int(np.median([ctx.per_cycle[r].index.max() for r in ids]))


def _seeds_to_place(high: dict) -> str:
    """The calibration seeds that would tell which side of the edge `high` lies on, as a plan."""
    phi = pd.Series(high["phi_values"], dtype=float).dropna()
    need = runs_for_difference(float(phi.std(ddof=1)), abs((90 - high["phi_w"]) / 2 - high["phi"]))
    return (f"{high['setting']}, its side of the edge: phi {high['phi']:.1f} deg against the edge's "
            f"{(90 - high['phi_w']) / 2:.1f} at SD {phi.std(ddof=1):.2g} needs "
            f"{calibration_seeds(need, len(phi), high.get('seed_core_s', np.nan))}, one cycle each "
            "(or a setting farther from the edge)")


def _edge_words(label: str, edge: tuple) -> str:
    """`label`, then a setting's 2 phi + phi_w (`_domain_edge`) with its interval, side and p, as the answer states it."""
    value, p_edge, side, half = edge
    return (f"{label} 2 phi + phi_w = {value:.1f}{_edge_interval(value, half)} deg ({side}"
            + (f", p = {p_edge:.2g} against 90" if np.isfinite(p_edge) else "") + ")")


def _run_price(high: dict, runs: int, cycles: int) -> str:
    """The core-hours of `runs` runs of `cycles` cycles of a calibrated setting, from its seeds: a
    run is one seed (fill, settling, a cycle) and `cycles - 1` more cycles at the seeds' cycle cost;
    where the seeds do not record their cycle's cost, each cycle is priced as a whole seed."""
    seed, cycle = high.get("seed_core_s", np.nan), high.get("seed_cycle_core_s", np.nan)
    if np.isfinite(seed) and np.isfinite(cycle):
        hours = runs * (seed + (cycles - 1) * cycle) / 3600
        return f", about {hours:.0f} core-hours (fill and settling once a run, {cycle:.0f} core-s a cycle)"
    hours = runs * cycles * seed / 3600
    if not np.isfinite(hours):
        return ""
    return f", at most about {hours:.0f} core-hours (each cycle priced as a whole calibration seed, fill included)"


def _localisation_answer(doc: "Doc", compare: pd.DataFrame, compared: list, trend: pd.DataFrame | None = None,
                         probed: list = (), plan: tuple[int, int] | None = None) -> None:
    """Question 4's row of the answers: settled where a setting known (at 95%) to lie outside the
    domain of the cyclic solution has a bulk share of the circulation that differs from the base's;
    otherwise what is missing: such a setting (the calibration seeds that would place one), its
    runs (`plan`: as many runs and cycles as resolved another setting, priced at its seeds' cost),
    or the runs per ensemble to resolve the flux shares."""
    if not compared:
        return
    words, closes, settled, sides = [], [], False, []
    for c in compared:
        high, side = c["high"], c["edge"][2]
        sides.append(side)
        text = _edge_words(high["setting"] + ":", c["edge"])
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
            closes.append(_seeds_to_place(high))
    for c in probed:
        high, side = c["high"], c["edge"][2]
        sides.append(side)
        words.append(_edge_words(high["setting"] + " (calibrated, no runs yet):", c["edge"]))
        if side == "outside the domain":
            cost = ""
            if plan is not None:
                runs, cycles = plan
                cost = f": {runs} runs of {cycles} cycles, as resolved another setting" + _run_price(high, runs, cycles)
            closes.append(f"{high['setting']}, outside the domain, its bulk share of the circulation against the "
                          "base's" + cost)
        elif side == "not known to lie on either side" and len(high["phi_values"]) >= 2:
            closes.append(_seeds_to_place(high))
    if "outside the domain" not in sides:
        closes.insert(0, "a setting known (at 95%) to lie outside the domain of the cyclic solution: none measured yet")
    if trend is not None and not trend.empty:
        words.append("toward the edge: " + _trend_words(trend))
    doc.answer(Answer("4. Bulk flow where the theory has no cyclic solution?", "; ".join(words),
                      "the side of 2 phi + phi_w = 90 deg by t on phi's seeds; bulk share of the circulation "
                      "by Welch's t against the base at the same stroke", settled, "; ".join(closes)))


def _bulk_against_base(doc: "Doc", ctx: Context, compare: pd.DataFrame, high) -> dict | None:
    """The bulk share of `high`'s runs against the base's: its paragraph and finding; returns
    {"high", "edge": `_domain_edge(high)`, "flux": (base's, high's, Welch) or None} for the answers
    (None without 2 runs a side)."""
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
    edge, p_edge, side, half = _domain_edge(high)
    domain = (f"2 phi + phi_w = {edge:.1f}{_edge_interval(edge, half)} deg, {abs(90 - edge):.1f} deg "
              + ("outside" if edge > 90 else "inside") + " the edge of the domain of the cyclic solution: "
              + side.replace("the domain", "it") + (f", p = {p_edge:.2g}" if np.isfinite(p_edge) else ""))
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
    return {"high": high, "edge": (edge, p_edge, side, half), "flux": flux}


def slope_drift(per_cycle: dict, runs: pd.DataFrame) -> pd.Series:
    """Each run's drift of its slope over its window (deg/cycle, index as `runs`): the least-squares
    slope of beta per cycle from the run's `steady_from_cycle` on; NaN under 3 cycles."""
    def drift(r):
        b = per_cycle[r["run_id"]]["beta_deg"]
        w = b[b.index >= r["steady_from_cycle"]].dropna()
        return float(stats.linregress(w.index.to_numpy(float), w.to_numpy(float)).slope) if len(w) >= 3 else np.nan
    return runs.apply(drift, axis=1) if len(runs) else pd.Series(dtype=float)
