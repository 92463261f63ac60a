"""Question 5 of the reproduction report, what a lid changes: `lid_comparison` compares each of
`LID_OBSERVABLES` with a lid and without (Welch's t, as a ratio or a difference, Holm over the
table), and `lid_section` writes its table, its figure of the slopes, its finding and the
question's answer per lid mass. `OBSERVABLES` names the report's per-run columns with their units
(the scale check compares by it too).
"""
from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import stats

from analysis.reports.answers import Answer, close_difference
from analysis.reports.context import Context, _core_s, _slopes
from analysis.reports.document import Doc, _pm
from analysis.views import reproduction as rf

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
QUESTION_OBSERVABLES = ("speed", "beta_steady_deg")   # what question 5 asks of: the flow and the slope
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


def _paper_direction_bounds(tested: pd.DataFrame) -> str:
    """What the 95% intervals exclude in the direction the paper reports (the lid slowing the
    flow, flattening the slope) where they straddle no change: 'these intervals exclude a slowing
    of more than x% and a flattening of more than y deg'; "" where none straddles."""
    parts = []
    for r in tested.itertuples():
        if r.column == "speed" and r.low < 1 < r.high:
            parts.append(f"a slowing of more than {(1 - r.low) * 100:.0f}%")
        elif r.column == "beta_steady_deg" and r.low < 0 < r.high:
            parts.append(f"a flattening of more than {-r.low:.2g} deg")
    return ("in the paper's direction these intervals exclude " + " and ".join(parts)) if parts else ""


def _lid_answer(doc: "Doc", kg: float, table: pd.DataFrame, core_s_per_run: float) -> None:
    """Question 5's row of the answers for one lid mass: settled where what the question asks of,
    the convection speed or the steady slope, changes with the lid over all the table's tests (Holm
    p < 0.05); another observable that changes is named but does not settle it. Otherwise the runs
    per ensemble that would resolve the convection speed's ratio these runs show."""
    tested = table[table["p"].notna()]
    if tested.empty:
        return
    changed = tested[tested["p_holm"] < 0.05]
    asked = changed[changed["column"].isin(QUESTION_OBSERVABLES)]
    words = "; ".join(f"{r.observable} {'x %.2f (%.2f to %.2f)' % (r.effect, r.low, r.high) if r.as_ratio else '%+.2g (%.2g to %.2g)' % (r.effect, r.low, r.high)}"
                      for r in tested.itertuples() if r.column in QUESTION_OBSERVABLES)
    bounds = _paper_direction_bounds(tested)
    closes = ""
    speed = tested[tested["column"] == "speed"]
    if asked.empty and len(speed):
        r = speed.iloc[0]
        closes = "the speed's ratio: " + close_difference([np.log(r["free"]), np.log(r["lid"])], float(np.log(r["effect"])),
                                                          core_s_per_run)
    doc.answer(Answer(f"5. The lid ({kg * 1e3:g} g): does it slow the flow and flatten the slope?",
                      (f"changes {', '.join(changed['observable'])}" if len(changed) else "no change resolved")
                      + (", not the flow's speed or the slope by a resolved amount" if len(changed) and asked.empty
                         else "") + f" ({words}, 95%)" + (f"; {bounds}" if bounds else ""),
                      f"Welch's t per observable, Holm over the table's {len(tested)} tests; n = "
                      f"{len(speed.iloc[0]['lid']) if len(speed) else '?'} with the lid, "
                      f"{len(speed.iloc[0]['free']) if len(speed) else '?'} free", not asked.empty, closes))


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
